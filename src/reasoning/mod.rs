//! MoPR, multi-object pose reasoning (paper §III-B): the Bayesian GMM and its SO(3)
//! generalization SaL-BGMM (Eq. 6–11), local ICP, and (later) the CEM loop of Algorithm 1.

pub mod bgmm;
pub mod icp;
pub mod salbgmm;
