//! Mixture-model estimators (DESIGN §2, §5.3): the variational Bayesian GMM with
//! scikit-learn parity ([`bgmm`], PRML §10.2) and its generalization to SO(3) and PCG(3),
//! SaL-BGMM ([`salbgmm`], paper §III-B-2, Eq. 6–11), which MoPR's cross-entropy loop fits to
//! its elite candidates and uses as the 3σ bounding volumes of the softened ELBO.
//!
//! Estimators only: they import [`crate::geometry`] and nothing above it.

pub mod bgmm;
pub mod salbgmm;
