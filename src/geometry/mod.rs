//! Geometry: Lie groups (SO(3)/SE(3)), symmetry sets, meshes and their file formats, object
//! models, pinhole intrinsics, polygon triangulation. Everything here is in metres and radians; millimetres appear
//! only in [`models_info`] and [`mesh_io`] at the BOP boundary.

pub mod hull;
pub mod instance;
pub mod lie;
pub mod mesh;
pub mod mesh_io;
pub mod model;
pub mod models_info;
pub mod pinhole;
pub mod primitives;
pub mod symmetry;
pub mod triangulate;

pub use instance::{InstanceId, NO_INSTANCE};
pub use mesh::{MeshError, TriMesh};
pub use pinhole::Intrinsics;
pub use symmetry::SymmetrySet;
