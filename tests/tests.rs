//! glint's integration tests: one binary (`autotests = false`), one module per area.
//! Heavy end-to-end checks are named `e2e_*` and kept small.

// Test helpers outside `#[test]` functions may unwrap: this whole crate is test code.
#![allow(clippy::unwrap_used, clippy::expect_used)]
mod bgmm;
mod camera;
mod dashboard;
mod export;
mod fuzz;
mod icp;
mod incremental;
mod layering;
mod linemod;
mod linemod_templates;
mod mesh_io;
mod metric;
mod mopr;
mod parts;
mod render;
mod segment;
mod segment_model;
mod server;
mod sim;
mod store;
mod support;
mod synth;
