//! Integration tests: parts (being written).
