//! # glint
//!
//! An edge appliance for robotic bin-picking of reflective metal parts seen by a low-cost
//! RGB-D camera (Intel RealSense D415). It implements Ni, Chew, Ang, Chirikjian, "Reasoning
//! and Learning a Perceptual Metric for Self-Training of Reflective Objects in Bin-Picking
//! with a Low-cost Camera", IEEE RA-L 2025.
//!
//! Data flows one way (DESIGN.md §2):
//! [`geometry`] → [`render`] / [`vision`] → [`linemod`] / [`reasoning`] → [`metric`] →
//! devices, store, server. Algorithm modules know nothing of HTTP, storage or devices.

#![deny(missing_docs)]
#![deny(unsafe_op_in_unsafe_fn)]

pub mod bop;
pub mod camera;
pub mod config;
pub mod eval;
pub mod geometry;
pub mod linemod;
pub mod metric;
pub mod parts;
pub mod reasoning;
pub mod render;
pub mod results;
pub mod server;
pub mod sim;
pub mod store;
pub mod vision;
