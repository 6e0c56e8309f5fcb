//! Picks a camera can act out (DESIGN.md §7 "sim … replays picks: a picked object is removed
//! and the rest re-settle"). Acting picks out is a capability, not part of every
//! [`Camera`]: a real camera only observes the cell and has none
//! ([`Camera::as_pickable`] is `None`, so [`act_out_pick`] refuses with
//! [`CameraError::Unsupported`]); the simulated camera is a [`PickableCamera`] that removes
//! the picked instance and lets the rest settle, so the incremental loop of the paper
//! (re-estimate after every pick) runs end to end without a robot.
//!
//! The robot-side flow this mirrors: the robot fetches the next pick (a pose), picks, and
//! reports the object position it picked. A simulated camera maps that position to the
//! instance whose ground-truth origin is nearest, within a tolerance.

use serde::{Deserialize, Serialize};

use super::{Camera, CameraError};

/// Default largest distance between a reported pick position and the ground-truth origin of
/// the instance it is matched to, metres: well below the spacing of two resting parts'
/// origins, above pose-estimation error of a correct pose (0.1 × diameter of a 5 cm part).
pub const DEFAULT_PICK_TOLERANCE_M: f64 = 0.02;

/// Which object a pick took.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PickTarget {
    /// The object whose origin is at this position in the camera frame (OpenCV axes).
    CameraPosition {
        /// Object origin in the camera frame, metres.
        cam_t_obj_m: [f64; 3],
        /// Largest accepted distance to the matched instance's origin, metres.
        tolerance_m: f64,
    },
    /// Simulated instance number `index` (an index into the current ground truth); for tests
    /// and demos, never what a robot reports.
    SimInstance {
        /// The instance index.
        index: usize,
    },
}

/// A pick to act out.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PickRequest {
    /// What was picked.
    pub target: PickTarget,
}

/// Why a camera that can simulate picks refused one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum PickRefusal {
    /// The tote holds no instance any more.
    #[error("the tote is empty")]
    EmptyTote,
    /// No instance origin lies within the tolerance of the requested position.
    #[error("no instance within {tolerance_m} m of the pick position (nearest {nearest_m:.4} m)")]
    NoInstanceNear {
        /// Distance to the nearest instance origin, metres.
        nearest_m: f64,
        /// The tolerance, metres.
        tolerance_m: f64,
    },
    /// An explicit instance index out of range.
    #[error("instance {index} does not exist (the tote holds {count})")]
    InstanceIndex {
        /// The requested index.
        index: usize,
        /// Instances in the tote.
        count: usize,
    },
    /// The request itself is invalid (non-finite position, non-positive tolerance).
    #[error("invalid pick request: {0}")]
    InvalidRequest(&'static str),
}

/// Physics after a pick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PickSettle {
    /// Physics steps until rest.
    pub steps: usize,
    /// Whether the rest criterion was met within the step cap.
    pub at_rest: bool,
    /// Largest displacement of a remaining instance's origin, metres.
    pub max_displacement_m: f64,
    /// Deepest interpenetration of two remaining meshes, metres.
    pub max_mesh_penetration_m: f64,
    /// Wall time of removal and re-settle, seconds.
    pub elapsed_s: f64,
}

/// What a pick did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PickOutcome {
    /// Index (into the ground truth before the pick) of the removed instance.
    pub removed_index: usize,
    /// Ground-truth origin of the removed instance in the camera frame, metres.
    pub removed_cam_t_obj_m: [f64; 3],
    /// Distance between the requested position and that origin, metres (0 for an explicit
    /// index).
    pub match_distance_m: f64,
    /// Instances before the pick.
    pub instances_before: usize,
    /// Instances after the pick (and the re-settle).
    pub instances_after: usize,
    /// The re-settle.
    pub settle: PickSettle,
    /// Whether the pick emptied the tote and a fresh one was dropped in its place.
    pub refilled: bool,
}

/// A camera that can act picks out (the simulator). Reached from a `dyn Camera` through
/// [`Camera::as_pickable`].
pub trait PickableCamera {
    /// Acts out a pick: removes the picked object from what the camera sees, so the next
    /// frames show the cell after the pick.
    ///
    /// # Errors
    /// [`CameraError::Unsupported`] when this configuration cannot simulate picks,
    /// [`CameraError::PickRefused`] when the request matches no object.
    fn pick(&mut self, request: &PickRequest) -> Result<PickOutcome, CameraError>;
}

/// Acts `request` out on `camera` if it is a [`PickableCamera`].
///
/// # Errors
/// [`CameraError::Unsupported`] for a camera that only observes; otherwise as
/// [`PickableCamera::pick`].
pub fn act_out_pick(
    camera: &mut dyn Camera,
    request: &PickRequest,
) -> Result<PickOutcome, CameraError> {
    match camera.as_pickable() {
        Some(p) => p.pick(request),
        None => Err(CameraError::Unsupported(
            "picks (this camera observes; only `sim` acts them out)".into(),
        )),
    }
}
