//! Procedural part library (placeholder, being written).
