//! # glint
//!
//! An edge appliance for robotic bin-picking of reflective metal parts seen by a low-cost
//! RGB-D camera (Intel RealSense D415). It implements Ni, Chew, Ang, Chirikjian, "Reasoning
//! and Learning a Perceptual Metric for Self-Training of Reflective Objects in Bin-Picking
//! with a Low-cost Camera", IEEE RA-L 2025.
//!
//! Data flows one way (DESIGN.md §2):
//! [`geometry`] → [`render`] / [`vision`] → [`linemod`] / [`reasoning`] → [`results`] /
//! [`picking`] → [`camera`] / [`store`] → [`server`] / CLI. Algorithm modules know nothing of
//! HTTP, storage or devices.
//!
//! - [`results`]: typed pose results (poses, scores, uncertainty, candidate sets, unposed
//!   reasons, diagnostics) with versioned JSON; what the store keeps and the server serves.
//! - [`picking`]: the pick policy (next pick, grasp and pre-grasp, base-frame transforms);
//!   pure, its own errors.
//! - [`camera`]: the [`camera::Camera`] trait and its devices; only the simulator is a
//!   [`camera::PickableCamera`].
//! - [`store`]: the sled scene store and its records ([`store::SceneId`],
//!   [`store::NewScene`], [`store::Pick`]), the one set the server uses.
//! - [`server`]: HTTP API, daemon and dashboard: maps the layers below to HTTP; logs through
//!   `tracing` (the binary installs the subscriber).
//!
//! Feature `test-support` (on for `cargo test` only) adds test fixtures to the API:
//! `store::synthetic`, `camera::Frame::test_pattern` and the `glint-store-writer` binary.

#![deny(missing_docs)]
#![deny(unsafe_op_in_unsafe_fn)]

pub mod bop;
pub mod camera;
pub mod config;
pub mod eval;
pub mod geometry;
pub mod linemod;
pub mod parts;
pub mod picking;
pub mod reasoning;
pub mod render;
pub mod results;
pub mod server;
pub mod sim;
pub mod store;
pub mod vision;
