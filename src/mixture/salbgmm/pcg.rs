//! Symmetry-aware two-pass SaL-BGMM (paper Eq. 11) and the PCG(3) = SO(3) × ℝ³ fit: SO(3)
//! clusters first, then one Euclidean BGMM on the translations of each cluster (paper
//! §III-B-2, Fig. 4(b)); sampling and the 3σ bounding tests of MoPR (DESIGN §5.2).

use nalgebra::{DMatrix, Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;

use super::{check_rotations, pick_weighted, SalBgmmError, So3Bgmm, So3BgmmFit, So3BgmmParams};
use crate::geometry::symmetry::SymmetrySet;
use crate::mixture::bgmm::{Bgmm, BgmmFit, BgmmParams, EFFECTIVE_WEIGHT_THRESHOLD};

/// Symmetry-aware SaL-BGMM (namespace of [`SalBgmm::fit_rotations`], [`SalBgmm::fit_poses`]).
#[derive(Debug, Clone, Copy)]
pub struct SalBgmm;

/// Parameters of the PCG(3) fit.
#[derive(Debug, Clone, PartialEq)]
pub struct SalBgmmParams {
    /// The SO(3) mixture (both passes).
    pub rotation: So3BgmmParams,
    /// The per-cluster translation mixtures (metres); `n_components` defaults to N_c = 10.
    pub translation: BgmmParams,
    /// Components with weight at or below this are ignored by sampling and bounding tests.
    pub weight_threshold: f64,
}

impl Default for SalBgmmParams {
    fn default() -> Self {
        Self {
            rotation: So3BgmmParams::default(),
            translation: BgmmParams::with_components(super::DEFAULT_MAX_COMPONENTS),
            weight_threshold: EFFECTIVE_WEIGHT_THRESHOLD,
        }
    }
}

/// Result of the two-pass rotation fit (Eq. 11).
#[derive(Debug, Clone)]
pub struct SalRotationFit {
    /// First pass on the raw rotations.
    pub first_pass: So3BgmmFit,
    /// Second pass on the symmetry-aligned rotations (the first pass again for a trivial
    /// symmetry group).
    pub fit: So3BgmmFit,
    /// R0: mean of the heaviest first-pass component.
    pub r0: Rotation3<f64>,
    /// R̂_t: each input replaced by its symmetric equivalent closest to R0.
    pub aligned: Vec<Rotation3<f64>>,
}

/// One SO(3) cluster of a [`PcgFit`] with its translation mixture.
#[derive(Debug, Clone)]
pub struct PcgCluster {
    /// Component index in the rotation fit.
    pub component: usize,
    /// Indices of the input poses hard-assigned to it (largest responsibility).
    pub members: Vec<usize>,
    /// Euclidean BGMM of the members' (aligned) translations, metres.
    pub translation: BgmmFit,
}

/// SaL-BGMM fitted on PCG(3).
#[derive(Debug, Clone)]
pub struct PcgFit {
    /// The rotation part.
    pub rotation: SalRotationFit,
    /// Clusters with at least one member.
    pub clusters: Vec<PcgCluster>,
    /// The poses after the symmetry alignment (`cam_t_obj·S`).
    pub aligned_poses: Vec<Isometry3<f64>>,
    symmetry: SymmetrySet,
    weight_threshold: f64,
}

/// A pose drawn from a [`PcgFit`].
#[derive(Debug, Clone, Copy)]
pub struct SampledPose {
    /// The pose (`cam_t_obj`).
    pub cam_t_obj: Isometry3<f64>,
    /// Index into [`PcgFit::clusters`].
    pub cluster: usize,
}

impl SalBgmm {
    /// Two passes of the Lie-group BGMM (paper Eq. 11): fit, take R0 = mean of the heaviest
    /// component, replace every R_t by `symmetry.closest_symmetric(R_t, R0)`, fit again.
    ///
    /// # Errors
    /// As [`So3Bgmm::fit`].
    pub fn fit_rotations(
        rotations: &[Rotation3<f64>],
        symmetry: &SymmetrySet,
        params: &So3BgmmParams,
    ) -> Result<SalRotationFit, SalBgmmError> {
        let first_pass = So3Bgmm::fit(rotations, params)?;
        let r0 = first_pass.means()[first_pass.heaviest()];
        if symmetry.is_trivial() {
            return Ok(SalRotationFit {
                fit: first_pass.clone(),
                first_pass,
                r0,
                aligned: rotations.to_vec(),
            });
        }
        let aligned: Vec<Rotation3<f64>> =
            rotations.iter().map(|r| symmetry.closest_symmetric(r, &r0)).collect();
        let fit = So3Bgmm::fit(&aligned, params)?;
        Ok(SalRotationFit { first_pass, fit, r0, aligned })
    }

    /// SaL-BGMM on PCG(3): the symmetry-aware rotation fit on the rotation parts, each pose
    /// aligned as a whole (`cam_t_obj·S`, so symmetries about off-centre axes move the
    /// translation consistently), then a Euclidean BGMM per rotation cluster on its members'
    /// translations.
    ///
    /// # Errors
    /// No poses, non-finite poses, invalid parameters.
    pub fn fit_poses(
        poses: &[Isometry3<f64>],
        symmetry: &SymmetrySet,
        params: &SalBgmmParams,
    ) -> Result<PcgFit, SalBgmmError> {
        let rotations: Vec<Rotation3<f64>> =
            poses.iter().map(|p| p.rotation.to_rotation_matrix()).collect();
        check_rotations(&rotations)?;
        for (index, p) in poses.iter().enumerate() {
            if !p.translation.vector.iter().all(|v| v.is_finite()) {
                return Err(SalBgmmError::NonFinite { index });
            }
        }
        let first_pass = So3Bgmm::fit(&rotations, &params.rotation)?;
        let r0 = first_pass.means()[first_pass.heaviest()];
        let (aligned_poses, fit) = if symmetry.is_trivial() {
            (poses.to_vec(), first_pass.clone())
        } else {
            let aligned: Vec<Isometry3<f64>> =
                poses.iter().map(|p| symmetry.closest_symmetric_pose(p, &r0)).collect();
            let rots: Vec<Rotation3<f64>> =
                aligned.iter().map(|p| p.rotation.to_rotation_matrix()).collect();
            let fit = So3Bgmm::fit(&rots, &params.rotation)?;
            (aligned, fit)
        };
        let aligned: Vec<Rotation3<f64>> =
            aligned_poses.iter().map(|p| p.rotation.to_rotation_matrix()).collect();
        let labels = fit.predict(&aligned);
        let mut clusters = Vec::new();
        for component in 0..fit.n_components() {
            let members: Vec<usize> =
                (0..poses.len()).filter(|&i| labels[i] == component).collect();
            if members.is_empty() {
                continue;
            }
            let t = DMatrix::from_fn(members.len(), 3, |i, j| {
                aligned_poses[members[i]].translation.vector[j]
            });
            let translation = Bgmm::fit(&t, &params.translation)?;
            clusters.push(PcgCluster { component, members, translation });
        }
        Ok(PcgFit {
            rotation: SalRotationFit { first_pass, fit, r0, aligned },
            clusters,
            aligned_poses,
            symmetry: symmetry.clone(),
            weight_threshold: params.weight_threshold,
        })
    }
}

impl PcgFit {
    /// Draws `n` poses (MoPR Algorithm 1, step 5 for t2 > 1): a cluster by its rotation
    /// weight, `R = Exp_{m_k}(τ)` with `τ ~ N(0, Σ_k)`, and a translation from that cluster's
    /// translation mixture.
    pub fn sample<R: Rng + ?Sized>(&self, n: usize, rng: &mut R) -> Vec<SampledPose> {
        let weights: Vec<f64> =
            self.clusters.iter().map(|c| self.rotation.fit.weights()[c.component]).collect();
        let mut out = Vec::with_capacity(n);
        if self.clusters.is_empty() {
            return out;
        }
        for _ in 0..n {
            let cluster = pick_weighted(&weights, rng);
            let c = &self.clusters[cluster];
            let r = self.rotation.fit.sample_component(c.component, rng);
            let t = c.translation.sample(1, rng).points;
            let cam_t_obj = Isometry3::from_parts(
                Translation3::new(t[(0, 0)], t[(0, 1)], t[(0, 2)]),
                UnitQuaternion::from_rotation_matrix(&r),
            );
            out.push(SampledPose { cam_t_obj, cluster });
        }
        out
    }

    /// MoPR's rotation bound `R ∈ B({R*})`: true when some effective component k has
    /// `‖Log_{m_k}(R̂)‖_{Σ_k} ≤ n_sigma`, with R̂ the symmetric equivalent of `r` closest
    /// to m_k.
    pub fn contains_rotation(&self, r: &Rotation3<f64>, n_sigma: f64) -> bool {
        let fit = &self.rotation.fit;
        (0..fit.n_components()).any(|k| {
            fit.weights()[k] > self.weight_threshold
                && fit
                    .mahalanobis(k, &self.symmetry.closest_symmetric(r, &fit.means()[k]))
                    .is_some_and(|m| m <= n_sigma)
        })
    }

    /// MoPR's translation bound: true when `t` (metres) lies within `n_sigma` Mahalanobis
    /// distance of an effective component of some cluster's translation mixture.
    pub fn contains_translation(&self, t: &Vector3<f64>, n_sigma: f64) -> bool {
        self.clusters.iter().any(|c| {
            c.translation
                .nearest_component(t.as_slice(), self.weight_threshold)
                .is_some_and(|d| d.mahalanobis <= n_sigma)
        })
    }
}
