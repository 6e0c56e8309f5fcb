//! Pose errors of the BOP toolkit (`pose_error.py`) and FFB6D (reference/algorithms.md §7–8):
//! ADD (mean distance of corresponding model points) and ADD-S (`adi`: for each GT-posed model
//! point, the distance to the nearest estimate-posed model point), in metres.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Point3};

/// BOP / FFB6D correctness threshold: error below 0.1 × diameter (`correct_th` in BOP).
pub const DEFAULT_CORRECT_FRACTION_OF_DIAMETER: f64 = 0.1;

/// Errors of pose evaluation.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PoseErrorError {
    /// No model points to evaluate with.
    #[error("pose error needs at least one model point")]
    NoPoints,
    /// A model point is NaN or infinite.
    #[error("model point {0} is not finite")]
    NonFinite(usize),
}

/// ADD: `mean_i ‖(R_e x_i + t_e) − (R_g x_i + t_g)‖` (BOP `add`), metres.
///
/// # Errors
/// No model points (the mean is undefined; BOP's numpy would give NaN), or a non-finite one.
pub fn add(
    model_points_m: &[Point3<f64>],
    cam_t_obj_est: &Isometry3<f64>,
    cam_t_obj_gt: &Isometry3<f64>,
) -> Result<f64, PoseErrorError> {
    check_points(model_points_m)?;
    Ok(mean_add(model_points_m, cam_t_obj_est, cam_t_obj_gt))
}

/// Model points usable for a pose error: at least one, all finite.
fn check_points(model_points_m: &[Point3<f64>]) -> Result<(), PoseErrorError> {
    if model_points_m.is_empty() {
        return Err(PoseErrorError::NoPoints);
    }
    match model_points_m.iter().position(|p| !p.coords.iter().all(|c| c.is_finite())) {
        Some(i) => Err(PoseErrorError::NonFinite(i)),
        None => Ok(()),
    }
}

/// The ADD mean over points checked by [`check_points`] (non-empty, so never NaN).
fn mean_add(points: &[Point3<f64>], est: &Isometry3<f64>, gt: &Isometry3<f64>) -> f64 {
    let sum: f64 = points.iter().map(|x| (est * x - gt * x).norm()).sum();
    sum / points.len() as f64
}

/// ADD-S evaluator for one model: the model points and a kd-tree over them, built once and
/// reused for every estimate (the BOP toolkit rebuilds a cKDTree per call).
///
/// ADD-S is computed in the model frame: for a GT point `p = T_g x_i`, the nearest
/// estimate-posed point `T_e x_j` is at the same distance as the nearest `x_j` to `T_e⁻¹ p`,
/// so one tree over the model points serves every pose.
///
/// The evaluator holds at least one finite point by construction ([`AddsEvaluator::new`]), so
/// its ADD and ADD-S are always defined (never NaN) and need no `Result`.
pub struct AddsEvaluator {
    points: Vec<Point3<f64>>,
    tree: ImmutableKdTree<f64, 3>,
}

impl std::fmt::Debug for AddsEvaluator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AddsEvaluator").field("points", &self.points.len()).finish()
    }
}

impl AddsEvaluator {
    /// Builds the evaluator over model points (metres, model frame).
    ///
    /// # Errors
    /// No points, or a non-finite point.
    pub fn new(model_points_m: &[Point3<f64>]) -> Result<Self, PoseErrorError> {
        check_points(model_points_m)?;
        let pts: Vec<[f64; 3]> = model_points_m.iter().map(|p| [p.x, p.y, p.z]).collect();
        Ok(Self { points: model_points_m.to_vec(), tree: ImmutableKdTree::new_from_slice(&pts) })
    }

    /// The model points.
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// ADD-S (BOP `adi`), metres.
    pub fn adds(&self, cam_t_obj_est: &Isometry3<f64>, cam_t_obj_gt: &Isometry3<f64>) -> f64 {
        // Model-frame query point for GT point i: T_e⁻¹ T_g x_i.
        let est_t_gt = cam_t_obj_est.inverse() * cam_t_obj_gt;
        let sum: f64 = self
            .points
            .iter()
            .map(|x| {
                let q = est_t_gt * x;
                self.tree.nearest_one::<SquaredEuclidean>(&[q.x, q.y, q.z]).distance.sqrt()
            })
            .sum();
        sum / self.points.len() as f64
    }

    /// ADD.
    pub fn add(&self, cam_t_obj_est: &Isometry3<f64>, cam_t_obj_gt: &Isometry3<f64>) -> f64 {
        mean_add(&self.points, cam_t_obj_est, cam_t_obj_gt)
    }

    /// The error used for correctness: ADD-S for symmetric parts, ADD otherwise (BOP "ad").
    pub fn ad(
        &self,
        cam_t_obj_est: &Isometry3<f64>,
        cam_t_obj_gt: &Isometry3<f64>,
        symmetric: bool,
    ) -> f64 {
        if symmetric {
            self.adds(cam_t_obj_est, cam_t_obj_gt)
        } else {
            self.add(cam_t_obj_est, cam_t_obj_gt)
        }
    }
}

/// `error < fraction · diameter` (BOP/FFB6D correctness).
pub fn is_correct(error_m: f64, diameter_m: f64, fraction: f64) -> bool {
    error_m < fraction * diameter_m
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn cloud(n: usize, seed: u64) -> Vec<Point3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                Point3::new(
                    rng.random_range(-0.03..0.03),
                    rng.random_range(-0.02..0.02),
                    rng.random_range(-0.01..0.01),
                )
            })
            .collect()
    }

    #[test]
    fn add_of_a_pure_translation_is_its_length() {
        let pts = cloud(500, 1);
        let gt = Isometry3::translation(0.1, 0.0, 0.6);
        let est = Isometry3::translation(0.1, 0.003, 0.6 + 0.004);
        assert!((add(&pts, &est, &gt).unwrap() - 0.005).abs() < 1e-12);
        let ev = AddsEvaluator::new(&pts).unwrap();
        assert!(ev.adds(&est, &gt) <= 0.005 + 1e-12);
        assert_eq!(ev.adds(&gt, &gt), 0.0);
    }

    #[test]
    fn adds_matches_brute_force() {
        let pts = cloud(300, 2);
        let ev = AddsEvaluator::new(&pts).unwrap();
        let gt = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.7),
            UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
        );
        let est = Isometry3::from_parts(
            Translation3::new(0.002, -0.001, 0.705),
            UnitQuaternion::from_euler_angles(0.15, 0.1, 0.35),
        );
        let brute: f64 = pts
            .iter()
            .map(|x| {
                let g = gt * x;
                pts.iter().map(|y| (est * y - g).norm()).fold(f64::INFINITY, f64::min)
            })
            .sum::<f64>()
            / pts.len() as f64;
        assert!((ev.adds(&est, &gt) - brute).abs() < 1e-12);
        assert!(ev.adds(&est, &gt) <= ev.add(&est, &gt));
    }

    #[test]
    fn adds_is_zero_under_a_symmetry_while_add_is_not() {
        // A ring of points is symmetric under rotations about z by the ring step.
        let n = 72;
        let pts: Vec<_> = (0..n)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / n as f64;
                Point3::new(0.02 * a.cos(), 0.02 * a.sin(), 0.0)
            })
            .collect();
        let ev = AddsEvaluator::new(&pts).unwrap();
        let gt = Isometry3::translation(0.0, 0.0, 0.5);
        let sym = UnitQuaternion::from_axis_angle(
            &Vector3::z_axis(),
            std::f64::consts::TAU * 5.0 / n as f64,
        );
        let est = gt * Isometry3::from_parts(Translation3::identity(), sym);
        assert!(ev.adds(&est, &gt) < 1e-12);
        assert!(ev.add(&est, &gt) > 0.005);
        assert!(!is_correct(ev.ad(&est, &gt, false), 0.04, DEFAULT_CORRECT_FRACTION_OF_DIAMETER));
        assert!(is_correct(ev.ad(&est, &gt, true), 0.04, DEFAULT_CORRECT_FRACTION_OF_DIAMETER));
    }

    #[test]
    fn rejects_bad_points() {
        assert_eq!(AddsEvaluator::new(&[]).unwrap_err(), PoseErrorError::NoPoints);
        let p = [Point3::origin(), Point3::new(0.0, f64::NAN, 0.0)];
        assert_eq!(AddsEvaluator::new(&p).unwrap_err(), PoseErrorError::NonFinite(1));
        let id = Isometry3::identity();
        assert_eq!(add(&[], &id, &id), Err(PoseErrorError::NoPoints));
        assert_eq!(add(&p, &id, &id), Err(PoseErrorError::NonFinite(1)));
    }
}
