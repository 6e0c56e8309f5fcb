//! Integration tests: render (being written).
