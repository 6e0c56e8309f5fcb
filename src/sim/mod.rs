//! Simulated totes (placeholder, being written).
