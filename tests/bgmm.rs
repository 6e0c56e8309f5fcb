//! Integration tests: bgmm (being written).
