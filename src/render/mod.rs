//! CPU rasterizer (placeholder, being written).
