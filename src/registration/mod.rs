//! Point-cloud registration estimators (DESIGN §2, §5.4): local ICP, point-to-point and
//! point-to-plane, on a kd-tree of the observed cloud built once and shared ([`icp`]; the
//! "local ICP, max correspondence 4 mm" of the paper's Algorithm 1).
//!
//! Estimators only: they import [`crate::geometry`] and nothing above it.

pub mod icp;
