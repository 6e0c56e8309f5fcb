//! Object models (placeholder, being written).
