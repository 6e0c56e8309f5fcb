//! Object symmetry sets in the BOP convention (reference/algorithms.md §7,
//! `get_symmetry_transformations`) and the symmetric-equivalent selection of paper Eq. 10.
//!
//! A symmetry is a transform `obj_T_obj' = S` with `model ∘ S = model`; a pose `cam_T_obj` is
//! then indistinguishable from `cam_T_obj · S`. Continuous symmetries are discretized into
//! `ceil(2π / step)` rotations about their axis through their offset point.

use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};

use super::lie::{geodesic_distance, rotation_from_matrix};
use super::models_info::{ModelInfoMm, MM_PER_M};

/// Default discretization step for continuous symmetries (rad). BOP uses 0.01 rad for
/// evaluation; 2° keeps the set small enough for MoPR's inner loops (180 elements).
pub const DEFAULT_CONTINUOUS_STEP_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;

/// Rotation part of a BOP discrete symmetry must be orthonormal to this tolerance.
const ORTHONORMAL_TOL: f64 = 1e-2;

/// Errors building a symmetry set.
#[derive(Debug, thiserror::Error)]
pub enum SymmetryError {
    /// A discrete symmetry's 3×3 block is not a rotation.
    #[error("discrete symmetry {index} is not a proper rotation (|RᵀR − I| = {deviation:.3e}, det = {det:.4})")]
    NotARotation {
        /// Index in `symmetries_discrete`.
        index: usize,
        /// Frobenius norm of RᵀR − I.
        deviation: f64,
        /// Determinant.
        det: f64,
    },
    /// The continuous step must be positive and below π.
    #[error("continuous symmetry step {0} rad must be in (0, π)")]
    BadStep(f64),
    /// A zero axis.
    #[error("continuous symmetry {0} has a zero axis")]
    ZeroAxis(usize),
}

/// A continuous symmetry in metres: rotation about `axis` through `offset_m`.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousSymmetry {
    /// Unit axis in the model frame.
    pub axis: Unit<Vector3<f64>>,
    /// A point on the axis, metres, model frame.
    pub offset_m: Vector3<f64>,
}

/// The symmetry group of a model as a finite list of transforms (identity first).
#[derive(Debug, Clone)]
pub struct SymmetrySet {
    transforms: Vec<Isometry3<f64>>,
    discrete_count: usize,
    continuous: Vec<ContinuousSymmetry>,
}

impl Default for SymmetrySet {
    fn default() -> Self {
        Self::identity()
    }
}

impl SymmetrySet {
    /// The trivial group (an asymmetric part).
    pub fn identity() -> Self {
        Self { transforms: vec![Isometry3::identity()], discrete_count: 0, continuous: Vec::new() }
    }

    /// Builds the set from discrete transforms (metres, identity optional) and continuous
    /// symmetries, composing both as BOP does (every discrete × every continuous step).
    ///
    /// # Errors
    /// [`SymmetryError::BadStep`] for a step outside (0, π).
    pub fn new(
        discrete: &[Isometry3<f64>],
        continuous: &[ContinuousSymmetry],
        continuous_step_rad: f64,
    ) -> Result<Self, SymmetryError> {
        if !(continuous_step_rad > 0.0 && continuous_step_rad < std::f64::consts::PI) {
            return Err(SymmetryError::BadStep(continuous_step_rad));
        }
        let mut base = vec![Isometry3::identity()];
        for d in discrete {
            if !is_identity(d) {
                base.push(*d);
            }
        }
        let mut cont_steps = vec![Isometry3::identity()];
        for c in continuous {
            let n = (2.0 * std::f64::consts::PI / continuous_step_rad).ceil() as usize;
            let mut next = Vec::with_capacity(cont_steps.len() * n);
            for i in 0..n {
                let angle = i as f64 * 2.0 * std::f64::consts::PI / n as f64;
                let r = UnitQuaternion::from_axis_angle(&c.axis, angle);
                // Rotation about a line through `offset`: t = −R·offset + offset.
                let t = c.offset_m - r * c.offset_m;
                let step = Isometry3::from_parts(Translation3::from(t), r);
                for s in &cont_steps {
                    next.push(step * s);
                }
            }
            cont_steps = next;
        }
        let mut transforms = Vec::with_capacity(base.len() * cont_steps.len());
        for b in &base {
            for c in &cont_steps {
                transforms.push(b * c);
            }
        }
        Ok(Self { transforms, discrete_count: base.len() - 1, continuous: continuous.to_vec() })
    }

    /// Builds the set from a BOP `models_info.json` entry (translations mm → m).
    ///
    /// # Errors
    /// A discrete entry whose rotation block is not orthonormal with det +1, a zero axis, or a
    /// bad step.
    pub fn from_bop(info: &ModelInfoMm, continuous_step_rad: f64) -> Result<Self, SymmetryError> {
        let mut discrete = Vec::with_capacity(info.symmetries_discrete.len());
        for (index, m) in info.symmetries_discrete.iter().enumerate() {
            if m.len() != 16 {
                return Err(SymmetryError::NotARotation {
                    index,
                    deviation: f64::NAN,
                    det: f64::NAN,
                });
            }
            let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
            let deviation = (r.transpose() * r - Matrix3::identity()).norm();
            let det = r.determinant();
            if !(deviation < ORTHONORMAL_TOL && det > 0.0) {
                return Err(SymmetryError::NotARotation { index, deviation, det });
            }
            let rot = rotation_from_matrix(&r);
            let t = Vector3::new(m[3], m[7], m[11]) / MM_PER_M;
            discrete.push(Isometry3::from_parts(
                Translation3::from(t),
                UnitQuaternion::from_rotation_matrix(&rot),
            ));
        }
        let mut continuous = Vec::with_capacity(info.symmetries_continuous.len());
        for (i, c) in info.symmetries_continuous.iter().enumerate() {
            let axis = Vector3::from(c.axis);
            let axis = Unit::try_new(axis, 1e-12).ok_or(SymmetryError::ZeroAxis(i))?;
            continuous
                .push(ContinuousSymmetry { axis, offset_m: Vector3::from(c.offset) / MM_PER_M });
        }
        Self::new(&discrete, &continuous, continuous_step_rad)
    }

    /// All transforms, identity first.
    pub fn transforms(&self) -> &[Isometry3<f64>] {
        &self.transforms
    }

    /// Number of elements (≥ 1).
    pub fn len(&self) -> usize {
        self.transforms.len()
    }

    /// Never true: the identity is always present.
    pub fn is_empty(&self) -> bool {
        self.transforms.is_empty()
    }

    /// True for the trivial group.
    pub fn is_trivial(&self) -> bool {
        self.transforms.len() == 1
    }

    /// The continuous symmetries the set was built from.
    pub fn continuous(&self) -> &[ContinuousSymmetry] {
        &self.continuous
    }

    /// Number of non-identity discrete generators given.
    pub fn discrete_count(&self) -> usize {
        self.discrete_count
    }

    /// Paper Eq. 10: among the symmetric equivalents `R_t·S` of `r_t`, the one with the
    /// smallest geodesic distance to `r_0`. (The paper writes `S·R_t` with S ranging over "the
    /// symmetric transformations of R_t"; for model-frame symmetries that set is `R_t·S`.)
    pub fn closest_symmetric(&self, r_t: &Rotation3<f64>, r_0: &Rotation3<f64>) -> Rotation3<f64> {
        let mut best = *r_t;
        let mut best_d = f64::INFINITY;
        for s in &self.transforms {
            let cand = r_t * s.rotation.to_rotation_matrix();
            let d = geodesic_distance(&cand, r_0);
            if d < best_d {
                best_d = d;
                best = cand;
            }
        }
        best
    }

    /// The symmetric-equivalent pose `cam_T_obj·S` closest in rotation to `reference`.
    pub fn closest_symmetric_pose(
        &self,
        cam_t_obj: &Isometry3<f64>,
        reference: &Rotation3<f64>,
    ) -> Isometry3<f64> {
        let mut best = *cam_t_obj;
        let mut best_d = f64::INFINITY;
        for s in &self.transforms {
            let cand = cam_t_obj * s;
            let d = geodesic_distance(&cand.rotation.to_rotation_matrix(), reference);
            if d < best_d {
                best_d = d;
                best = cand;
            }
        }
        best
    }

    /// Symmetry-aware rotation distance: `min_S d(R_a·S, R_b)`.
    pub fn rotation_distance(&self, r_a: &Rotation3<f64>, r_b: &Rotation3<f64>) -> f64 {
        geodesic_distance(&self.closest_symmetric(r_a, r_b), r_b)
    }

    /// Applies symmetry `index` to a model point.
    pub fn apply(&self, index: usize, p: &Point3<f64>) -> Option<Point3<f64>> {
        self.transforms.get(index).map(|s| s * p)
    }
}

fn is_identity(t: &Isometry3<f64>) -> bool {
    t.rotation.angle() < 1e-9 && t.translation.vector.norm() < 1e-12
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::models_info::read_models_info;
    use std::f64::consts::PI;

    fn z_fold(n: usize) -> SymmetrySet {
        let d: Vec<_> = (1..n)
            .map(|k| {
                Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(
                        &Vector3::z_axis(),
                        2.0 * PI * k as f64 / n as f64,
                    ),
                )
            })
            .collect();
        SymmetrySet::new(&d, &[], DEFAULT_CONTINUOUS_STEP_RAD).unwrap()
    }

    #[test]
    fn discrete_group_is_closed() {
        let s = z_fold(4);
        assert_eq!(s.len(), 4);
        for a in s.transforms() {
            for b in s.transforms() {
                let ab = a * b;
                let found = s
                    .transforms()
                    .iter()
                    .any(|c| (c.to_homogeneous() - ab.to_homogeneous()).abs().max() < 1e-9);
                assert!(found, "closure fails");
            }
        }
    }

    #[test]
    fn continuous_discretization_has_expected_size_and_keeps_axis_points() {
        let c = ContinuousSymmetry {
            axis: Vector3::y_axis(),
            offset_m: Vector3::new(0.01, 0.0, -0.02),
        };
        let s = SymmetrySet::new(&[], &[c], 0.1).unwrap();
        assert_eq!(s.len(), (2.0 * PI / 0.1).ceil() as usize);
        // Points on the axis line are fixed by every element.
        let on_axis = Point3::new(0.01, 0.37, -0.02);
        for t in s.transforms() {
            assert!((t * on_axis - on_axis).norm() < 1e-12);
        }
    }

    #[test]
    fn closest_symmetric_undoes_a_symmetry() {
        let s = z_fold(4);
        let r0 = Rotation3::from_euler_angles(0.3, -0.2, 1.0);
        let s2 = Rotation3::from_axis_angle(&Vector3::z_axis(), PI);
        let rt = r0 * s2 * Rotation3::from_euler_angles(0.01, 0.0, 0.0);
        let hat = s.closest_symmetric(&rt, &r0);
        assert!(geodesic_distance(&hat, &r0) < 0.011);
        assert!(s.rotation_distance(&rt, &r0) < 0.011);
        assert!(geodesic_distance(&rt, &r0) > 3.0);
    }

    #[test]
    fn from_bop_reads_the_shared_symmetries() {
        let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../shared/models/public/models_info.json");
        let infos = read_models_info(&path).unwrap();
        assert!(SymmetrySet::from_bop(&infos[&1], DEFAULT_CONTINUOUS_STEP_RAD)
            .unwrap()
            .is_trivial());
        assert_eq!(
            SymmetrySet::from_bop(&infos[&3], DEFAULT_CONTINUOUS_STEP_RAD).unwrap().len(),
            2
        );
        let cont = SymmetrySet::from_bop(&infos[&4], DEFAULT_CONTINUOUS_STEP_RAD).unwrap();
        assert_eq!(cont.len(), 180);
        assert!(SymmetrySet::new(&[], &[], 0.0).is_err());
    }
}
