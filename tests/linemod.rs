//! Integration tests: linemod (being written).
