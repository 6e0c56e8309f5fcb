//! Integration tests: mesh_io (being written).
