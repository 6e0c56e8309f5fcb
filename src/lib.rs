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
//! | 0 | [`geometry`] | SO(3)/SE(3), symmetries, meshes and mesh I/O, polygon triangulation, object models, instance ids |
//! | 0 | [`hash`] | FNV-1a 64: template cache keys, stored-blob checksums (a leaf: imports nothing) |
//! | 0 | [`onnx`] | the process's ONNX Runtime library (`ort`, `load-dynamic`) and session builder, shared by the learned models |
//! | 1 | [`parts`] | the procedural part library (embedded default objects) |
//! | 1 | [`render`], [`vision`] | CPU rasterizer (depth, normals, ids, contours; pose overlays); image ops, the one instance-boundary definition (O/E) |
//! | 1 | [`mixture`], [`registration`] | estimators: BGMM / SaL-BGMM (Eq. 6–11); local ICP |
//! | 1 | [`results`] | typed pose results: poses, scores, uncertainty, candidate sets, unposed reasons, diagnostics; versioned JSON |
//! | 2 | [`linemod`], [`eval`] | LINE-2D, occlusion-aware matching, model templates, pose hypotheses; ADD(-S) metrics and matching |
//! | 3 | [`bop`] | BOP dataset I/O; the one PNG codec (depth overflow is an error) and pose ↔ mm conversion, shared by sim, store and server |
//! | 3 | [`mopr`] | MoPR (paper §III-B, Algorithm 1): constraints, occlusion latents, SaL-BGMM inside the CEM with local ICP, the outer loop, baselines |
//! | 3 | [`metric`] | the learned perceptual metric: training-data generation, the pinned model I/O, crop preparation, ONNX Runtime sessions (`ort`), sliding-window voting |
//! | 3 | [`segment`] | instance segmentation of the camera's frames: the learned segmenter (pinned I/O, frame preparation, centre-offset decoding, ONNX session) and the classical baseline (background planes, depth / normal / colour discontinuities, region growing) |
//! | 3 | [`picking`] | the pick policy: next pick, grasp and pre-grasp, base-frame transforms (pure) |
//! | 4 | [`sim`] | simulated totes, mixed totes and pick sequences (the testbed and the sim camera's engine) |
//! | 5 | [`camera`] | the [`camera::Camera`] trait and its devices (RealSense D4xx, sim, replay); only the simulator is a [`camera::PickableCamera`] |
//! | 6 | [`store`] | scene store (sled index, one folder per scene) and its records ([`store::SceneId`], [`store::NewScene`], [`store::Pick`]), the one set the server uses |
//! | 7 | [`config`] | daemon config; its `[store]` section becomes a [`store::StoreConfig`] (retention, disk reserve) |
//! | 8 | [`server`], [`experiments`] | HTTP API, daemon and dashboard (logs through `tracing`); measurement harnesses used by the CLI |
//!
//! Algorithm modules know nothing of HTTP, storage or devices.
//!
//! Feature `test-support` (on for `cargo test` only) adds test fixtures to the API:
//! `store::synthetic`, `camera::Frame::test_pattern` and the `glint-store-writer` binary.

#![deny(missing_docs)]
#![deny(unsafe_op_in_unsafe_fn)]

pub mod bop;
pub mod camera;
pub mod config;
pub mod eval;
pub mod experiments;
pub mod geometry;
pub mod hash;
pub mod linemod;
pub mod metric;
pub mod mixture;
pub mod mopr;
pub mod onnx;
pub mod parts;
pub mod picking;
pub mod registration;
pub mod render;
pub mod results;
pub mod segment;
pub mod server;
pub mod sim;
pub mod store;
pub mod vision;
