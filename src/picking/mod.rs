//! Pick policy (DESIGN.md §2 `picking/`, §7 "next pick … via a configured hand-eye
//! transform, grasp point from the part's pick points, pre-pick approach"): which pose of a
//! scene's [`PoseResults`] the robot should pick next, and that pose, its grasp and its
//! pre-grasp in the robot base frame.
//!
//! Pure: it knows results and geometry, nothing of HTTP, the store or cameras. The server
//! maps [`PickingError`] to HTTP statuses. The rule is documented in [`policy`]; the gripper
//! and bin checks are in [`approach`]. Frames follow `a_t_b` = pose of `b` in frame `a`:
//! `base_t_obj = base_t_cam · cam_t_obj`, `base_t_grasp = base_t_obj · obj_t_grasp`.

pub mod approach;
pub mod policy;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

pub use approach::{BinBox, Gripper};
pub use policy::{PartGeometry, PartLibrary, RejectReason, Rejections};

use crate::results::{ObjectPose, PoseResults, PoseSource, PoseUncertainty, StoredPose};

/// Default distance of the pre-pick pose behind the grasp along the gripper's approach axis
/// (grasp frame +z), metres.
pub const DEFAULT_APPROACH_DISTANCE_M: f64 = 0.10;
/// Default lowest pose score a next pick may have.
pub const DEFAULT_MIN_PICK_SCORE: f64 = 0.0;
/// Default lowest visible fraction of a next pick (when the results give one).
pub const DEFAULT_MIN_VISIBLE_FRACTION: f64 = 0.5;
/// Default: scores closer than this count as equal in [`choose_next_pick`]; the topmost
/// wins then.
pub const DEFAULT_SCORE_TIE: f64 = 0.02;
/// Default largest rotation σ of a next pick, radians (10°).
pub const DEFAULT_MAX_ROTATION_SIGMA_RAD: f64 = 0.1745;
/// Default largest translation σ of a next pick, metres.
pub const DEFAULT_MAX_TRANSLATION_SIGMA_M: f64 = 0.005;
/// Default largest angle between a grasp's approach axis and straight down, radians: no
/// limit (π), because with the default identity hand-eye transform the base frame is the
/// camera's, whose −z is not the tote's down. Set `pick.max_approach_tilt_deg` (60° is
/// typical) once `pick.base_t_cam` is calibrated; the least tilted grasp is used either way.
pub const DEFAULT_MAX_APPROACH_TILT_RAD: f64 = std::f64::consts::PI;
/// Name of the robot base frame in [`NextPick::frame`].
pub const BASE_FRAME: &str = "base";

/// Errors of the pick policy.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PickingError {
    /// No pose passes the rule of [`policy`].
    #[error("none of the {poses} poses is pickable ({})", reasons(rejected))]
    NothingPickable {
        /// Poses in the results.
        poses: usize,
        /// Why each was rejected, counted per reason.
        rejected: Rejections,
    },
    /// A reported instance is not an index of the results.
    #[error("there are {poses} poses, no instance {instance}")]
    UnknownInstance {
        /// The reported index.
        instance: u32,
        /// Poses in the results.
        poses: usize,
    },
    /// A reported position has a non-finite coordinate.
    #[error("`position_m` must be finite")]
    NonFinitePosition,
}

/// `reason: count, …` of a rejection tally.
fn reasons(r: &Rejections) -> String {
    let parts: Vec<String> = r
        .iter()
        .map(|(k, n)| {
            let name = serde_json::to_value(k)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default();
            format!("{name}: {n}")
        })
        .collect();
    parts.join(", ")
}

/// How the next pick is chosen and where the robot goes (validated by `config`'s `[pick]`).
#[derive(Debug, Clone, PartialEq)]
pub struct PickPolicy {
    /// Hand-eye calibration `base_t_cam` (camera → robot base), metres. Default identity:
    /// poses come out in the camera frame until the cell is calibrated.
    pub base_t_cam: Isometry3<f64>,
    /// Grasp pose in the object frame `obj_t_grasp` for parts without an override; the
    /// gripper approaches along the grasp frame's +z. Default identity: grasp at the model
    /// origin with the object's axes.
    pub default_obj_t_grasp: Isometry3<f64>,
    /// Per-part `obj_t_grasp` overrides, by BOP object id.
    pub obj_t_grasp_by_obj: Vec<(u32, Isometry3<f64>)>,
    /// Pre-pick distance behind the grasp along the approach axis, metres; default
    /// [`DEFAULT_APPROACH_DISTANCE_M`].
    pub approach_distance_m: f64,
    /// Lowest score a next pick may have; default [`DEFAULT_MIN_PICK_SCORE`].
    pub min_score: f64,
    /// Lowest visible fraction a next pick may have (results that give one); default
    /// [`DEFAULT_MIN_VISIBLE_FRACTION`].
    pub min_visible_fraction: f64,
    /// Largest rotation σ (results that give one); default
    /// [`DEFAULT_MAX_ROTATION_SIGMA_RAD`].
    pub max_rotation_sigma_rad: f64,
    /// Largest translation σ; default [`DEFAULT_MAX_TRANSLATION_SIGMA_M`].
    pub max_translation_sigma_m: f64,
    /// Largest angle between the approach axis and straight down (base −z); default
    /// [`DEFAULT_MAX_APPROACH_TILT_RAD`].
    pub max_approach_tilt_rad: f64,
    /// Scores within this count as equal (the topmost wins); default [`DEFAULT_SCORE_TIE`].
    pub score_tie: f64,
    /// The tote interior in the base frame; `None` (default): no bin check (configure it
    /// for a real cell).
    pub bin_box: Option<BinBox>,
    /// The gripper cylinder checked along the approach.
    pub gripper: Gripper,
}

impl Default for PickPolicy {
    fn default() -> Self {
        Self {
            base_t_cam: Isometry3::identity(),
            default_obj_t_grasp: Isometry3::identity(),
            obj_t_grasp_by_obj: Vec::new(),
            approach_distance_m: DEFAULT_APPROACH_DISTANCE_M,
            min_score: DEFAULT_MIN_PICK_SCORE,
            min_visible_fraction: DEFAULT_MIN_VISIBLE_FRACTION,
            max_rotation_sigma_rad: DEFAULT_MAX_ROTATION_SIGMA_RAD,
            max_translation_sigma_m: DEFAULT_MAX_TRANSLATION_SIGMA_M,
            max_approach_tilt_rad: DEFAULT_MAX_APPROACH_TILT_RAD,
            score_tie: DEFAULT_SCORE_TIE,
            bin_box: None,
            gripper: Gripper::default(),
        }
    }
}

/// Frame of a reported pick position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PositionFrame {
    /// Robot base frame (what [`NextPick`] hands out).
    #[default]
    Base,
    /// Camera frame.
    Camera,
}

impl PickPolicy {
    /// `obj_t_grasp` of object `obj_id` (its override, else the default).
    pub fn obj_t_grasp(&self, obj_id: u32) -> Isometry3<f64> {
        self.obj_t_grasp_by_obj
            .iter()
            .find(|(id, _)| *id == obj_id)
            .map_or(self.default_obj_t_grasp, |(_, t)| *t)
    }

    /// `base_t_obj = base_t_cam · cam_t_obj` of a pose.
    pub fn base_t_obj(&self, pose: &ObjectPose) -> Isometry3<f64> {
        self.base_t_cam * pose.cam_t_obj()
    }

    /// A reported object position in the camera frame, metres.
    ///
    /// # Errors
    /// [`PickingError::NonFinitePosition`].
    pub fn cam_position(
        &self,
        position_m: [f64; 3],
        frame: PositionFrame,
    ) -> Result<[f64; 3], PickingError> {
        if !position_m.iter().all(|v| v.is_finite()) {
            return Err(PickingError::NonFinitePosition);
        }
        Ok(match frame {
            PositionFrame::Camera => position_m,
            PositionFrame::Base => {
                let c = self.base_t_cam.inverse() * Point3::from(position_m);
                [c.x, c.y, c.z]
            }
        })
    }
}

/// A rigid transform in JSON: rotation row-major 3×3 and translation in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseJson {
    /// Rotation, row-major.
    pub r: [f64; 9],
    /// Translation, metres.
    pub t_m: [f64; 3],
}

impl PoseJson {
    /// From an isometry.
    pub fn from_isometry(p: &Isometry3<f64>) -> Self {
        let stored = StoredPose::from_isometry(p);
        Self { r: stored.cam_r_obj, t_m: stored.cam_t_obj_m }
    }
}

/// The chosen pose, the grasp and the approach in the robot base frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NextPick {
    /// Index of the pose in the scene's results (report it back as `instance`).
    pub instance: u32,
    /// BOP object id.
    pub obj_id: u32,
    /// The pose's score.
    pub score: f64,
    /// The pose's spread, when the estimator gives one.
    pub uncertainty: Option<PoseUncertainty>,
    /// Its visible fraction, when the estimator gives one.
    pub visib_fract: Option<f64>,
    /// Why the other poses were not chosen, counted per reason.
    pub rejected: Rejections,
    /// Whether the part is symmetric (the pose is one representative).
    pub symmetric: bool,
    /// Who produced the pose.
    pub source: PoseSource,
    /// Frame of the `base_*` poses: always [`BASE_FRAME`] (identity hand-eye = camera
    /// frame).
    pub frame: &'static str,
    /// The object in the robot base frame: `base_t_cam · cam_t_obj`.
    pub base_t_obj: PoseJson,
    /// The grasp: `base_t_obj · obj_t_grasp` (per-part offset from the policy).
    pub base_t_grasp: PoseJson,
    /// The pre-grasp: the grasp moved back along its +z (approach axis) by
    /// [`PickPolicy::approach_distance_m`].
    pub base_t_pregrasp: PoseJson,
    /// The object in the camera frame, as estimated.
    pub cam_t_obj: PoseJson,
}

/// The next pick among `results` by the rule of [`policy`], with the grasps and voxels of
/// `library` (parts missing there use the configured grasp and are no obstacle).
///
/// # Errors
/// [`PickingError::NothingPickable`] with the counts per reason.
pub fn choose_next_pick(
    results: &PoseResults,
    policy: &PickPolicy,
    library: &PartLibrary,
) -> Result<NextPick, PickingError> {
    let chosen = policy.choose(results, library)?;
    let best = &results.objects[chosen.instance as usize];
    let cam = best.cam_t_obj();
    let base_t_obj = policy.base_t_cam * cam;
    let base_t_grasp = base_t_obj * chosen.obj_t_grasp;
    let back = Translation3::new(0.0, 0.0, -policy.approach_distance_m);
    let base_t_pregrasp = base_t_grasp * Isometry3::from_parts(back, UnitQuaternion::identity());
    Ok(NextPick {
        instance: chosen.instance,
        obj_id: best.obj_id,
        score: best.score,
        uncertainty: best.uncertainty,
        visib_fract: best.visib_fract,
        rejected: chosen.rejected,
        symmetric: best.symmetric,
        source: best.source,
        frame: BASE_FRAME,
        base_t_obj: PoseJson::from_isometry(&base_t_obj),
        base_t_grasp: PoseJson::from_isometry(&base_t_grasp),
        base_t_pregrasp: PoseJson::from_isometry(&base_t_pregrasp),
        cam_t_obj: PoseJson::from_isometry(&cam),
    })
}

/// The camera-frame origin of pose `instance` of `results` (what a robot's instance pick
/// refers to).
///
/// # Errors
/// [`PickingError::UnknownInstance`].
pub fn instance_cam_t_obj_m(
    results: &PoseResults,
    instance: u32,
) -> Result<[f64; 3], PickingError> {
    results
        .objects
        .get(instance as usize)
        .map(|o| o.cam_t_obj_m)
        .ok_or(PickingError::UnknownInstance { instance, poses: results.objects.len() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn pose(score: f64, z_cam: f64, visib: Option<f64>) -> ObjectPose {
        let cam_t_obj = Isometry3::translation(0.0, 0.0, z_cam);
        ObjectPose {
            visib_fract: visib,
            ..ObjectPose::new(1, &cam_t_obj, score, PoseSource::External)
        }
    }

    /// Camera looking down 1 m above the base origin: base z = 1 − cam z.
    fn looking_down() -> PickPolicy {
        let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        PickPolicy {
            base_t_cam: Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.0), flip),
            ..PickPolicy::default()
        }
    }

    #[test]
    fn rule_prefers_score_then_topmost_and_skips_occluded() {
        let policy = looking_down();
        let r = PoseResults::new(vec![
            pose(0.8, 0.7, None),
            pose(0.8, 0.6, Some(0.9)),
            pose(0.95, 0.5, Some(0.2)),
            pose(f64::NAN, 0.4, None),
        ]);
        let p = choose_next_pick(&r, &policy, &PartLibrary::new()).unwrap();
        assert_eq!(p.instance, 1, "tie on score → topmost; 2 is occluded; 3 has no score");
        assert_eq!(p.rejected.get(&RejectReason::Occluded), Some(&1));
        assert_eq!(p.rejected.get(&RejectReason::LowScore), Some(&1));
        assert_eq!(p.rejected.get(&RejectReason::Outranked), Some(&1));
        assert!((p.base_t_obj.t_m[2] - 0.4).abs() < 1e-12);
        // Pre-grasp 10 cm back along the grasp z, which points down in the base frame.
        assert!((p.base_t_pregrasp.t_m[2] - 0.5).abs() < 1e-12, "{:?}", p.base_t_pregrasp);
        let none = PoseResults::new(vec![pose(0.9, 0.5, Some(0.1))]);
        let e = choose_next_pick(&none, &policy, &PartLibrary::new()).unwrap_err();
        assert_eq!(
            e,
            PickingError::NothingPickable {
                poses: 1,
                rejected: [(RejectReason::Occluded, 1)].into_iter().collect()
            }
        );
        assert!(e.to_string().contains("occluded: 1"), "{e}");
    }

    #[test]
    fn grasp_offsets_and_reported_positions_use_the_hand_eye_transform() {
        let mut policy = looking_down();
        let offset = Isometry3::translation(0.0, 0.0, 0.02);
        policy.obj_t_grasp_by_obj.push((1, offset));
        assert_eq!(policy.obj_t_grasp(1), offset);
        assert_eq!(policy.obj_t_grasp(2), Isometry3::identity());
        let r = PoseResults::new(vec![pose(0.5, 0.6, None)]);
        let p = choose_next_pick(&r, &policy, &PartLibrary::new()).unwrap();
        // The grasp z points down in the base frame: 2 cm below the object origin (base z 0.4).
        assert!((p.base_t_grasp.t_m[2] - 0.38).abs() < 1e-12, "{:?}", p.base_t_grasp);
        let cam = policy.cam_position([0.1, 0.2, 0.4], PositionFrame::Base).unwrap();
        assert!((Vector3::from(cam) - Vector3::new(0.1, -0.2, 0.6)).norm() < 1e-12, "{cam:?}");
        assert_eq!(policy.cam_position(cam, PositionFrame::Camera), Ok(cam));
        assert_eq!(
            policy.cam_position([f64::NAN, 0.0, 0.0], PositionFrame::Camera),
            Err(PickingError::NonFinitePosition)
        );
        let r = PoseResults::new(vec![pose(0.5, 0.6, None)]);
        assert_eq!(instance_cam_t_obj_m(&r, 0), Ok([0.0, 0.0, 0.6]));
        assert_eq!(
            instance_cam_t_obj_m(&r, 1),
            Err(PickingError::UnknownInstance { instance: 1, poses: 1 })
        );
    }
}
