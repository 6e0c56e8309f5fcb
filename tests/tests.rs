//! glint's integration tests: one binary (`autotests = false`), one module per area.
//! Heavy end-to-end checks are named `e2e_*` and kept small.

mod bgmm;
mod camera;
mod icp;
mod linemod;
mod linemod_templates;
mod mesh_io;
mod parts;
mod render;
mod sim;
mod support;
