//! Image operations (placeholder, being written).
