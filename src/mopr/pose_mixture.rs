//! SaL-BGMM as MoPR's cross-entropy loop uses it (paper §III-B-2, DESIGN §5.3–5.4): fitted to
//! the top-K hypotheses {T*} it gives the bounding volumes B({R*}), B({t*}) of Eq. 15; fitted
//! to the elite candidates of a CEM round it is sampled for the next round (step 5, t2 > 1);
//! its spread at the final pose is reported as the pose's uncertainty.
//!
//! Variants for paper Tab. 1 ([`MixtureKind`]): SaL-BGMM (row 6), the Lie-group BGMM without
//! the symmetry alignment of Eq. 11 (row 2), and a Euclidean BGMM on 6-D (rotation vector,
//! translation), symmetry-aligned the same way (row 1, "pure BGMM").
//!
//! Bounds: `R ∈ B({R*})` when, for some effective component k, the symmetric equivalent R̂ of
//! R closest to m_k has `‖Log_{m_k} R̂‖` within nσ under `Σ_k + σ_min² I`; the translation bound
//! holds when the projection of t lies within Δ_thr pixels of the projection of the nearest
//! point of some component's nσ ellipsoid (radial projection onto the ellipsoid — exact for
//! spheres, a close upper bound otherwise). The floors σ_min are ours: a cluster of one or two
//! hypotheses has the mixture's `reg_covar` as covariance (a 3σ region of milliradians), which
//! no ICP-refined candidate can stay inside; the rotation floor is a fraction of the template
//! sampling step, so every rotation the templates cannot tell apart from a hypothesis is in.

use nalgebra::{DMatrix, Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;

use super::{MixtureKind, MoprError};
use crate::geometry::lie::{log_at, so3_exp, so3_log};
use crate::geometry::{Intrinsics, SymmetrySet};
use crate::mixture::bgmm::{Bgmm, BgmmFit, BgmmParams, EFFECTIVE_WEIGHT_THRESHOLD};
use crate::mixture::salbgmm::{PcgFit, SalBgmm, SalBgmmParams, So3BgmmParams};

/// A fitted pose mixture.
#[derive(Debug, Clone)]
pub struct PoseMixture {
    inner: Inner,
    symmetry: SymmetrySet,
}

#[derive(Debug, Clone)]
enum Inner {
    Lie(Box<PcgFit>),
    Euclidean { fit: Box<BgmmFit> },
}

/// One Gaussian of a bound: mean and inverse (floored) covariance.
#[derive(Debug, Clone, Copy)]
struct RotationBall {
    mean: Rotation3<f64>,
    /// Mean of the component in its chart (zero for the Lie case, the mean rotation vector
    /// minus `log(mean)` otherwise).
    offset: Vector3<f64>,
    inv_cov: Matrix3<f64>,
    euclidean: bool,
}

#[derive(Debug, Clone, Copy)]
struct TranslationBall {
    mean: Vector3<f64>,
    inv_cov: Matrix3<f64>,
}

/// The bounding volumes of Eq. 15.
#[derive(Debug, Clone)]
pub struct Bounds {
    rotations: Vec<RotationBall>,
    translations: Vec<TranslationBall>,
    symmetry: SymmetrySet,
    n_sigma: f64,
}

fn floored_inverse(cov: &Matrix3<f64>, floor: f64) -> Matrix3<f64> {
    let c = cov + Matrix3::identity() * floor * floor;
    c.try_inverse().unwrap_or_else(|| Matrix3::identity() / (floor * floor).max(f64::EPSILON))
}

fn mat3(m: &DMatrix<f64>, r0: usize) -> Matrix3<f64> {
    Matrix3::from_fn(|r, c| m[(r0 + r, r0 + c)])
}

impl PoseMixture {
    /// Fits `poses` (`cam_t_obj`) with `kind`, at most `max_components` components.
    ///
    /// # Errors
    /// No poses, non-finite poses.
    pub fn fit(
        poses: &[Isometry3<f64>],
        symmetry: &SymmetrySet,
        kind: MixtureKind,
        max_components: usize,
        seed: u64,
    ) -> Result<Self, MoprError> {
        let k = max_components.min(poses.len()).max(1);
        let rotation = So3BgmmParams { n_components: k, seed, ..So3BgmmParams::default() };
        let translation = BgmmParams { seed, ..BgmmParams::with_components(k) };
        let inner = match kind {
            MixtureKind::SalBgmm | MixtureKind::LieNoSymmetry => {
                let sym = if kind == MixtureKind::SalBgmm {
                    symmetry.clone()
                } else {
                    SymmetrySet::identity()
                };
                let params = SalBgmmParams {
                    rotation,
                    translation,
                    weight_threshold: EFFECTIVE_WEIGHT_THRESHOLD,
                };
                Inner::Lie(Box::new(SalBgmm::fit_poses(poses, &sym, &params)?))
            }
            MixtureKind::RotationVector => {
                let six = |ps: &[Isometry3<f64>]| {
                    DMatrix::from_fn(ps.len(), 6, |i, c| {
                        if c < 3 {
                            so3_log(&ps[i].rotation.to_rotation_matrix())[c]
                        } else {
                            ps[i].translation.vector[c - 3]
                        }
                    })
                };
                let params = BgmmParams { seed, ..BgmmParams::with_components(k) };
                let first = Bgmm::fit(&six(poses), &params)
                    .map_err(crate::mixture::salbgmm::SalBgmmError::from)?;
                let fit = if symmetry.is_trivial() {
                    first
                } else {
                    let heaviest = (0..first.n_components())
                        .max_by(|&a, &b| first.weights()[a].total_cmp(&first.weights()[b]))
                        .unwrap_or(0);
                    let m = &first.means()[heaviest];
                    let r0 = so3_exp(&Vector3::new(m[0], m[1], m[2]));
                    let aligned: Vec<Isometry3<f64>> =
                        poses.iter().map(|p| symmetry.closest_symmetric_pose(p, &r0)).collect();
                    Bgmm::fit(&six(&aligned), &params)
                        .map_err(crate::mixture::salbgmm::SalBgmmError::from)?
                };
                Inner::Euclidean { fit: Box::new(fit) }
            }
        };
        Ok(Self { inner, symmetry: symmetry.clone() })
    }

    /// Draws `n` poses (step 5 for t2 > 1).
    pub fn sample<R: Rng + ?Sized>(&self, n: usize, rng: &mut R) -> Vec<Isometry3<f64>> {
        match &self.inner {
            Inner::Lie(fit) => fit.sample(n, rng).into_iter().map(|s| s.cam_t_obj).collect(),
            Inner::Euclidean { fit } => {
                let s = fit.sample(n, rng).points;
                (0..n)
                    .map(|i| {
                        let r = so3_exp(&Vector3::new(s[(i, 0)], s[(i, 1)], s[(i, 2)]));
                        Isometry3::from_parts(
                            Translation3::new(s[(i, 3)], s[(i, 4)], s[(i, 5)]),
                            UnitQuaternion::from_rotation_matrix(&r),
                        )
                    })
                    .collect()
            }
        }
    }

    /// The nσ bounding volumes, with the σ floors (module docs).
    pub fn bounds(
        &self,
        n_sigma: f64,
        rotation_floor_rad: f64,
        translation_floor_m: f64,
    ) -> Bounds {
        let mut rotations = Vec::new();
        let mut translations = Vec::new();
        let mut push_t = |mean: Vector3<f64>, cov: Matrix3<f64>| {
            translations.push(TranslationBall {
                mean,
                inv_cov: floored_inverse(&cov, translation_floor_m),
            });
        };
        match &self.inner {
            Inner::Lie(fit) => {
                let rf = &fit.rotation.fit;
                for k in 0..rf.n_components() {
                    if rf.weights()[k] > EFFECTIVE_WEIGHT_THRESHOLD {
                        rotations.push(RotationBall {
                            mean: rf.means()[k],
                            offset: Vector3::zeros(),
                            inv_cov: floored_inverse(&rf.covariances()[k], rotation_floor_rad),
                            euclidean: false,
                        });
                    }
                }
                for c in &fit.clusters {
                    let tf = &c.translation;
                    for k in 0..tf.n_components() {
                        if tf.weights()[k] > EFFECTIVE_WEIGHT_THRESHOLD {
                            let m = &tf.means()[k];
                            push_t(Vector3::new(m[0], m[1], m[2]), mat3(&tf.covariances()[k], 0));
                        }
                    }
                }
            }
            Inner::Euclidean { fit } => {
                for k in 0..fit.n_components() {
                    if fit.weights()[k] <= EFFECTIVE_WEIGHT_THRESHOLD {
                        continue;
                    }
                    let m = &fit.means()[k];
                    let rv = Vector3::new(m[0], m[1], m[2]);
                    let cov = &fit.covariances()[k];
                    rotations.push(RotationBall {
                        mean: so3_exp(&rv),
                        offset: rv,
                        inv_cov: floored_inverse(&mat3(cov, 0), rotation_floor_rad),
                        euclidean: true,
                    });
                    push_t(Vector3::new(m[3], m[4], m[5]), mat3(cov, 3));
                }
            }
        }
        Bounds { rotations, translations, symmetry: self.symmetry.clone(), n_sigma }
    }

    /// The spread at `pose`: the rotation and translation covariances of the components the
    /// pose is nearest to (Mahalanobis), `None` without components.
    pub fn spread_at(&self, pose: &Isometry3<f64>) -> Option<(Matrix3<f64>, Matrix3<f64>)> {
        let r = pose.rotation.to_rotation_matrix();
        let t = pose.translation.vector;
        match &self.inner {
            Inner::Lie(fit) => {
                let rf = &fit.rotation.fit;
                let (ci, _) = fit
                    .clusters
                    .iter()
                    .enumerate()
                    .filter_map(|(ci, c)| {
                        let m = rf.means()[c.component];
                        let aligned = self.symmetry.closest_symmetric(&r, &m);
                        rf.mahalanobis(c.component, &aligned).map(|d| (ci, d))
                    })
                    .min_by(|a, b| a.1.total_cmp(&b.1))?;
                let cluster = &fit.clusters[ci];
                let tf = &cluster.translation;
                let k = tf.nearest_component(t.as_slice(), EFFECTIVE_WEIGHT_THRESHOLD)?.component;
                Some((rf.covariances()[cluster.component], mat3(&tf.covariances()[k], 0)))
            }
            Inner::Euclidean { fit } => {
                let mut x = so3_log(&r);
                let c0 = fit.nearest_component(
                    &[x[0], x[1], x[2], t.x, t.y, t.z],
                    EFFECTIVE_WEIGHT_THRESHOLD,
                )?;
                let m = &fit.means()[c0.component];
                let mean = so3_exp(&Vector3::new(m[0], m[1], m[2]));
                x = so3_log(&self.symmetry.closest_symmetric(&r, &mean));
                let c = fit
                    .nearest_component(
                        &[x[0], x[1], x[2], t.x, t.y, t.z],
                        EFFECTIVE_WEIGHT_THRESHOLD,
                    )?
                    .component;
                let cov = &fit.covariances()[c];
                Some((mat3(cov, 0), mat3(cov, 3)))
            }
        }
    }
}

impl Bounds {
    /// `R ∈ B({R*})` (module docs).
    pub fn contains_rotation(&self, r: &Rotation3<f64>) -> bool {
        self.rotations.iter().any(|b| {
            let aligned = self.symmetry.closest_symmetric(r, &b.mean);
            let u =
                if b.euclidean { so3_log(&aligned) - b.offset } else { log_at(&b.mean, &aligned) };
            (u.transpose() * b.inv_cov * u)[(0, 0)].sqrt() <= self.n_sigma
        })
    }

    /// The translation constraint of Eq. 15: the projections of t and of the nearest point of
    /// B({t*}) are less than `delta_px` apart.
    pub fn translation_ok(&self, t: &Vector3<f64>, k: &Intrinsics, delta_px: f64) -> bool {
        let project = |p: &Vector3<f64>| -> Option<(f64, f64)> {
            (p.z > 0.0).then(|| (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy))
        };
        let Some((u, v)) = project(t) else {
            return false;
        };
        self.translations.iter().any(|b| {
            let d = t - b.mean;
            let m = (d.transpose() * b.inv_cov * d)[(0, 0)].sqrt();
            if m <= self.n_sigma {
                return true;
            }
            let nearest = b.mean + d * (self.n_sigma / m);
            project(&nearest)
                .is_some_and(|(un, vn)| ((u - un).powi(2) + (v - vn).powi(2)).sqrt() < delta_px)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn poses_around(
        r: &Rotation3<f64>,
        t: Vector3<f64>,
        n: usize,
        spread: f64,
        seed: u64,
    ) -> Vec<Isometry3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let w = Vector3::from_fn(|_, _| (rng.random::<f64>() - 0.5) * 2.0 * spread);
                let dt = Vector3::from_fn(|_, _| (rng.random::<f64>() - 0.5) * 0.002);
                let rr = r * so3_exp(&w);
                Isometry3::from_parts(
                    Translation3::from(t + dt),
                    UnitQuaternion::from_rotation_matrix(&rr),
                )
            })
            .collect()
    }

    #[test]
    fn bounds_contain_the_data_and_exclude_far_poses_for_every_kind() {
        let r = Rotation3::from_euler_angles(0.3, -0.2, 1.0);
        let t = Vector3::new(0.02, -0.01, 0.6);
        let poses = poses_around(&r, t, 30, 0.05, 1);
        let k = Intrinsics::d415_color_1280x720();
        for kind in [MixtureKind::SalBgmm, MixtureKind::LieNoSymmetry, MixtureKind::RotationVector]
        {
            let m = PoseMixture::fit(&poses, &SymmetrySet::identity(), kind, 10, 0).unwrap();
            let b = m.bounds(3.0, 0.01, 0.001);
            assert!(b.contains_rotation(&r), "{kind:?}");
            let far = r * so3_exp(&Vector3::new(0.0, 0.0, 1.0));
            assert!(!b.contains_rotation(&far), "{kind:?}");
            assert!(b.translation_ok(&t, &k, 5.0));
            assert!(!b.translation_ok(&(t + Vector3::new(0.03, 0.0, 0.0)), &k, 5.0));
            // Sampling stays near the data; the spread is of the data's order.
            let mut rng = ChaCha8Rng::seed_from_u64(2);
            let s = m.sample(50, &mut rng);
            assert_eq!(s.len(), 50);
            assert!(s.iter().all(|p| p.rotation.to_rotation_matrix().angle_to(&r) < 0.4));
            let (cr, ct) = m.spread_at(&poses[0]).unwrap();
            assert!(cr.trace() > 0.0 && cr.trace() < 0.05 && ct.trace() < 1e-4, "{cr} {ct}");
        }
    }

    #[test]
    fn a_single_hypothesis_bound_is_as_wide_as_the_floor() {
        let r = Rotation3::from_euler_angles(0.1, 0.2, 0.3);
        let p = [Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.6),
            UnitQuaternion::from_rotation_matrix(&r),
        )];
        let m =
            PoseMixture::fit(&p, &SymmetrySet::identity(), MixtureKind::SalBgmm, 10, 0).unwrap();
        let floor = 0.1;
        let b = m.bounds(3.0, floor, 0.002);
        let step = |angle: f64| r * so3_exp(&Vector3::new(angle, 0.0, 0.0));
        assert!(b.contains_rotation(&step(2.5 * floor)));
        assert!(!b.contains_rotation(&step(3.5 * floor)));
    }
}
