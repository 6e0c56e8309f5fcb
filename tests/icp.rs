//! Integration tests: icp (being written).
