//! Mesh file formats (placeholder, being written).
