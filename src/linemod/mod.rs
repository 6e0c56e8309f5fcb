//! LINE-2D (placeholder, being written).
