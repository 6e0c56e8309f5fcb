//! Point-cloud registration estimators (DESIGN §2, §5.4): local ICP, point-to-point and
//! point-to-plane, on a kd-tree of the observed cloud built once and shared ([`icp`]; the
//! "local ICP, max correspondence 4 mm" of the paper's Algorithm 1).
//!
//! [`lattice`] finds exact nearest neighbours among depth-image points in the image itself
//! (no tree), for ICP targets and Chamfer distances.
//!
//! Estimators only: they import [`crate::geometry`] and nothing above it.

pub mod icp;
pub mod lattice;
