//! # glint
//!
//! An edge appliance for robotic bin-picking of reflective metal parts seen by a low-cost
//! RGB-D camera (Intel RealSense D415). It implements Ni, Chew, Ang, Chirikjian, "Reasoning
//! and Learning a Perceptual Metric for Self-Training of Reflective Objects in Bin-Picking
//! with a Low-cost Camera", IEEE RA-L 2025.
//!
//! # Module map (DESIGN.md §2)
//!
//! Layers, lowest first; a module imports only from layers below it (checked by the
//! integration test `layering::no_upward_or_circular_imports`):
//!
//! | layer | modules | what |
//! |---|---|---|
//! | 0 | [`geometry`] | SO(3)/SE(3), symmetries, meshes and mesh I/O, object models, instance ids |
//! | 1 | [`parts`] | the procedural part library (embedded default objects) |
//! | 1 | [`render`], [`vision`] | CPU rasterizer (depth, normals, ids, contours); image ops, the one instance-boundary definition (O/E) |
//! | 1 | [`mixture`], [`registration`] | estimators: BGMM / SaL-BGMM (Eq. 6–11); local ICP |
//! | 1 | [`results`] | typed pose results: poses, scores, uncertainty, candidates, diagnostics |
//! | 2 | [`linemod`], [`eval`] | LINE-2D, occlusion-aware matching, model templates, pose hypotheses; ADD(-S) metrics and matching |
//! | 3 | [`bop`] | BOP dataset I/O |
//! | 4 | [`sim`] | simulated totes (the testbed and the sim camera's engine) |
//! | 5 | [`camera`] | devices: RealSense D4xx, sim, replay |
//! | 6 | [`store`], [`config`] | sled scene store; daemon config |
//! | 7 | [`server`], [`experiments`] | HTTP daemon; measurement harnesses used by the CLI |
//!
//! Algorithm modules know nothing of HTTP, storage or devices.

#![deny(missing_docs)]
#![deny(unsafe_op_in_unsafe_fn)]

pub mod bop;
pub mod camera;
pub mod config;
pub mod eval;
pub mod experiments;
pub mod geometry;
pub mod linemod;
pub mod mixture;
pub mod mopr;
pub mod parts;
pub mod registration;
pub mod render;
pub mod results;
pub mod server;
pub mod sim;
pub mod store;
pub mod vision;
