//! The pick loop of the API (DESIGN.md §7 "next pick", "pick feedback → incremental
//! update"; the paper's incremental MoPR re-estimates after every pick):
//!
//! 1. `GET next-pick` chooses a pose of the newest scene's results ([`choose_next_pick`]) and
//!    returns it in the robot base frame (`base_T_cam` from the config) with the part's grasp
//!    and pre-grasp poses;
//! 2. the robot picks and reports it with `POST picks` (the object position it picked, or the
//!    results instance); the server asks the camera to act the pick out (the sim camera
//!    removes the instance and re-settles the rest; a real camera only observes), captures
//!    the next scene from the first frame after the pick and records the pick;
//! 3. MoPR (when it lands) fills the new scene's results slot, and the loop goes on.

use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::handlers::{
    blocking, page_bounds, path_id, read_body, scene_missing, PageParams, Paged,
};
use super::repo::{
    unix_ms_now, NewScene, ObjectPose, PickRecord, PoseResults, PoseSource, SceneId, SceneSummary,
};
use super::{ApiError, AppState, SceneEvent};
use crate::camera::{CameraError, Frame, PickOutcome, PickRefusal, PickRequest, PickTarget};
use crate::config::PickConfig;

/// Scores closer than this count as equal in [`choose_next_pick`]; the topmost wins then.
pub const SCORE_TIE_EPS: f64 = 1e-9;

/// Errors of the camera-side half of a pick.
#[derive(Debug, thiserror::Error)]
pub enum CameraControlError {
    /// The camera refused or failed the pick.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// No frame arrived after the pick within the configured wait.
    #[error("no camera frame after the pick")]
    NoFrame,
    /// The camera thread is gone or busy.
    #[error("camera control unavailable: {0}")]
    Unavailable(String),
}

/// What the camera did for a pick and the first frame after it.
#[derive(Debug, Clone)]
pub struct PickCapture {
    /// The camera's account of the pick; `None` when it only observes.
    pub outcome: Option<PickOutcome>,
    /// The first frame read after the pick.
    pub frame: Frame,
}

/// A pick for the camera: what to act out, and whether a camera that cannot act picks out
/// should just observe (a robot's pick) or refuse (an explicit simulated pick).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPick {
    /// The pick to act out; `None`: nothing was removed (a failed grasp), only observe.
    pub request: Option<PickRequest>,
    /// Observe instead of failing when the camera cannot simulate picks.
    pub observe_if_unsupported: bool,
}

/// The camera side of `POST picks`. The daemon implements it over its camera thread; tests
/// may use fakes.
pub trait CameraControl: Send + Sync {
    /// Acts `pick` out and returns the first frame after it (blocking).
    ///
    /// # Errors
    /// See [`CameraControlError`].
    fn pick_and_capture(&self, pick: CameraPick) -> Result<PickCapture, CameraControlError>;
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
    fn from_iso(p: &Isometry3<f64>) -> Self {
        let m = p.rotation.to_rotation_matrix().into_inner();
        let mut r = [0.0; 9];
        for (i, v) in r.iter_mut().enumerate() {
            *v = m[(i / 3, i % 3)];
        }
        let t = p.translation.vector;
        Self { r, t_m: [t.x, t.y, t.z] }
    }
}

/// `cam_T_obj` of a stored pose (the rotation re-orthonormalised).
pub fn cam_t_obj(p: &ObjectPose) -> Isometry3<f64> {
    let m = Matrix3::from_row_slice(&p.cam_r_obj);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    Isometry3::from_parts(Translation3::from(Vector3::from(p.cam_t_obj_m)), q)
}

/// `GET next-pick`: the chosen pose, the grasp and the approach in the robot base frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NextPick {
    /// The scene the pose belongs to (report it back in `POST picks`).
    pub scene_id: SceneId,
    /// Index of the pose in the scene's results (report it back as `instance`).
    pub instance: u32,
    /// BOP object id.
    pub obj_id: u32,
    /// The pose's score.
    pub score: f64,
    /// Whether the part is symmetric (the pose is one representative).
    pub symmetric: bool,
    /// Who produced the pose.
    pub source: PoseSource,
    /// Frame of the `base_*` poses: always `"base"` (identity hand-eye = camera frame).
    pub frame: &'static str,
    /// The object in the robot base frame: `base_T_cam · cam_T_obj`.
    pub base_t_obj: PoseJson,
    /// The grasp: `base_T_obj · obj_T_grasp` (per-part offset from the config).
    pub base_t_grasp: PoseJson,
    /// The pre-grasp: the grasp moved back along its +z (approach axis) by
    /// `pick.approach_distance_m`.
    pub base_t_pregrasp: PoseJson,
    /// The object in the camera frame, as estimated.
    pub cam_t_obj: PoseJson,
}

/// The next pick among `results` (documented rule): candidates have a finite score of at
/// least `config.min_score` and, when the estimator gives one, a visible fraction of at least
/// `config.min_visible_fraction` (occluded parts are poor picks); the highest score wins,
/// and scores within [`SCORE_TIE_EPS`] go to the topmost object (largest base-frame z of its
/// origin, i.e. the one nothing lies on). `None` without a candidate.
pub fn choose_next_pick(
    scene_id: SceneId,
    results: &PoseResults,
    config: &PickConfig,
) -> Option<NextPick> {
    let candidates = results.objects.iter().enumerate().filter(|(_, o)| {
        o.score.is_finite()
            && o.score >= config.min_score
            && o.visib_fract.is_none_or(|v| v >= config.min_visible_fraction)
    });
    let height = |o: &ObjectPose| (config.base_t_cam * Point3::from(o.cam_t_obj_m)).z;
    let (i, best) = candidates.max_by(|(_, a), (_, b)| {
        if (a.score - b.score).abs() <= SCORE_TIE_EPS {
            height(a).total_cmp(&height(b))
        } else {
            a.score.total_cmp(&b.score)
        }
    })?;
    let cam = cam_t_obj(best);
    let base_t_obj = config.base_t_cam * cam;
    let base_t_grasp = base_t_obj * config.obj_t_grasp(best.obj_id);
    let back = Translation3::new(0.0, 0.0, -config.approach_distance_m);
    let base_t_pregrasp = base_t_grasp * Isometry3::from_parts(back, UnitQuaternion::identity());
    Some(NextPick {
        scene_id,
        instance: u32::try_from(i).ok()?,
        obj_id: best.obj_id,
        score: best.score,
        symmetric: best.symmetric,
        source: best.source,
        frame: "base",
        base_t_obj: PoseJson::from_iso(&base_t_obj),
        base_t_grasp: PoseJson::from_iso(&base_t_grasp),
        base_t_pregrasp: PoseJson::from_iso(&base_t_pregrasp),
        cam_t_obj: PoseJson::from_iso(&cam),
    })
}

fn pick_config(state: &AppState) -> PickConfig {
    state.inner.pick.get().map(|w| w.config.clone()).unwrap_or_default()
}

pub(crate) async fn next_pick(State(state): State<AppState>) -> Result<Json<NextPick>, ApiError> {
    let config = pick_config(&state);
    blocking(&state, move |r| {
        let id = r
            .latest_id()
            .map_err(ApiError::internal)?
            .ok_or_else(|| ApiError::NotFound { what: "captured scene".into() })?;
        let poses = r
            .pose_results(id)
            .map_err(ApiError::internal)?
            .ok_or(ApiError::NoPoseResults { scene_id: id })?;
        choose_next_pick(id, &poses, &config).map(Json).ok_or_else(|| ApiError::Conflict {
            code: "no_pick_candidate",
            message: format!(
                "no pose of scene {id} passes the pick rule (score >= {}, visible >= {})",
                config.min_score, config.min_visible_fraction
            ),
        })
    })
    .await
}

/// `GET scenes/{id}/poses`.
#[derive(Debug, Serialize)]
pub(crate) struct ScenePoses {
    scene_id: SceneId,
    schema_version: u32,
    objects: Vec<ObjectPose>,
}

fn scene_results(r: &dyn super::SceneRepository, id: SceneId) -> Result<PoseResults, ApiError> {
    r.get(id).map_err(ApiError::internal)?.ok_or_else(|| scene_missing(id))?;
    r.pose_results(id).map_err(ApiError::internal)?.ok_or(ApiError::NoPoseResults { scene_id: id })
}

pub(crate) async fn scene_poses(
    State(state): State<AppState>,
    id: Result<Path<SceneId>, PathRejection>,
) -> Result<Json<ScenePoses>, ApiError> {
    let id = path_id(id)?;
    blocking(&state, move |r| {
        let p = scene_results(r, id)?;
        Ok(Json(ScenePoses { scene_id: id, schema_version: p.schema_version, objects: p.objects }))
    })
    .await
}

/// `GET scenes/{id}/poses/{index}`: one pose, also in the robot base frame.
#[derive(Debug, Serialize)]
pub(crate) struct OnePose {
    scene_id: SceneId,
    instance: u32,
    pose: ObjectPose,
    base_t_obj: PoseJson,
}

pub(crate) async fn scene_pose(
    State(state): State<AppState>,
    path: Result<Path<(SceneId, u32)>, PathRejection>,
) -> Result<Json<OnePose>, ApiError> {
    let (id, index) = path.map(|Path(p)| p).map_err(|_| ApiError::BadRequest {
        message: "scene id and pose index must be non-negative integers".into(),
    })?;
    let config = pick_config(&state);
    blocking(&state, move |r| {
        let p = scene_results(r, id)?;
        let pose =
            p.objects.get(index as usize).cloned().ok_or_else(|| ApiError::NotFound {
                what: format!("pose {index} of scene {id}"),
            })?;
        let base_t_obj = PoseJson::from_iso(&(config.base_t_cam * cam_t_obj(&pose)));
        Ok(Json(OnePose { scene_id: id, instance: index, pose, base_t_obj }))
    })
    .await
}

/// Frame of a reported pick position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PositionFrame {
    /// Robot base frame (what `next-pick` hands out).
    #[default]
    Base,
    /// Camera frame.
    Camera,
}

/// `POST picks` body. Exactly one of `instance`, `position_m`, `sim_instance`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PickBody {
    /// The scene the pick was planned on.
    pub scene_id: SceneId,
    /// Whether the grasp succeeded (default true); a failed grasp removes nothing.
    #[serde(default = "default_true")]
    pub success: bool,
    /// Index of the picked pose in the scene's results (`next-pick`'s `instance`).
    pub instance: Option<u32>,
    /// Origin of the picked object (`next-pick`'s `base_t_obj.t_m`), metres.
    pub position_m: Option<[f64; 3]>,
    /// Frame of `position_m` (default `base`).
    #[serde(default)]
    pub frame: PositionFrame,
    /// Simulated instance to remove (sim camera only; tests and demos).
    pub sim_instance: Option<u32>,
}

fn default_true() -> bool {
    true
}

/// `POST picks` reply.
#[derive(Debug, Serialize)]
pub(crate) struct PickReply {
    pick: PickRecord,
    scene: SceneSummary,
}

fn unprocessable(code: &'static str, message: String) -> ApiError {
    ApiError::Unprocessable { code, message }
}

/// The camera request a validated body asks for, and what the record keeps of it.
struct Planned {
    pick: CameraPick,
    instance: Option<u32>,
    cam_t_obj_m: Option<[f64; 3]>,
}

fn plan(
    body: &PickBody,
    results: Option<&PoseResults>,
    config: &PickConfig,
) -> Result<Planned, ApiError> {
    let targets = [body.instance.is_some(), body.position_m.is_some(), body.sim_instance.is_some()];
    if targets.iter().filter(|&&t| t).count() != 1 {
        return Err(ApiError::BadRequest {
            message: "give exactly one of `instance`, `position_m` or `sim_instance`".into(),
        });
    }
    let position = |cam: [f64; 3]| PickTarget::CameraPosition {
        cam_t_obj_m: cam,
        tolerance_m: config.match_tolerance_m,
    };
    let (target, instance, cam, observe) = if let Some(i) = body.sim_instance {
        (PickTarget::SimInstance { index: i as usize }, Some(i), None, false)
    } else if let Some(i) = body.instance {
        let results = results.ok_or(ApiError::NoPoseResults { scene_id: body.scene_id })?;
        let pose = results.objects.get(i as usize).ok_or_else(|| {
            unprocessable(
                "unknown_instance",
                format!(
                    "scene {} has {} poses, no instance {i}",
                    body.scene_id,
                    results.objects.len()
                ),
            )
        })?;
        (position(pose.cam_t_obj_m), Some(i), Some(pose.cam_t_obj_m), true)
    } else {
        let p = body.position_m.unwrap_or_default();
        if !p.iter().all(|v| v.is_finite()) {
            return Err(ApiError::BadRequest { message: "`position_m` must be finite".into() });
        }
        let cam = match body.frame {
            PositionFrame::Camera => p,
            PositionFrame::Base => {
                let c = config.base_t_cam.inverse() * Point3::from(p);
                [c.x, c.y, c.z]
            }
        };
        (position(cam), None, Some(cam), true)
    };
    let request = body.success.then_some(PickRequest { target });
    Ok(Planned {
        pick: CameraPick { request, observe_if_unsupported: observe },
        instance,
        cam_t_obj_m: cam,
    })
}

fn camera_error(e: CameraControlError) -> ApiError {
    match e {
        CameraControlError::Camera(CameraError::PickRefused(r)) => match r {
            PickRefusal::EmptyTote => {
                ApiError::Conflict { code: "tote_empty", message: r.to_string() }
            }
            PickRefusal::NoInstanceNear { .. } => unprocessable("no_instance_near", r.to_string()),
            PickRefusal::InstanceIndex { .. } => unprocessable("unknown_instance", r.to_string()),
            PickRefusal::InvalidRequest(_) => ApiError::BadRequest { message: r.to_string() },
        },
        CameraControlError::Camera(CameraError::Unsupported(what)) => ApiError::Conflict {
            code: "pick_unsupported",
            message: format!("the camera cannot simulate {what}"),
        },
        CameraControlError::NoFrame => ApiError::NoFrame,
        other => ApiError::internal(other),
    }
}

pub(crate) async fn post_pick(
    State(state): State<AppState>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let body = read_body(body)?;
    let body: PickBody = serde_json::from_slice(&body)
        .map_err(|e| ApiError::BadRequest { message: format!("invalid pick body: {e}") })?;
    let wiring = state.inner.pick.get().cloned().ok_or(ApiError::CameraUnavailable)?;
    let config = wiring.config.clone();
    let id = body.scene_id;
    let results = blocking(&state, move |r| {
        if r.get(id).map_err(ApiError::internal)?.is_none() {
            return Err(unprocessable("unknown_scene", format!("scene {id} does not exist")));
        }
        r.pose_results(id).map_err(ApiError::internal)
    })
    .await?;
    let planned = plan(&body, results.as_ref(), &config)?;
    let camera = wiring.camera.clone();
    let capture = tokio::task::spawn_blocking(move || camera.pick_and_capture(planned.pick))
        .await
        .map_err(ApiError::internal)?
        .map_err(camera_error)?;
    let record = PickRecord {
        scene_id: id,
        time_unix_ms: unix_ms_now(),
        success: body.success,
        instance: planned.instance,
        cam_t_obj_m: planned.cam_t_obj_m,
        next_scene_id: None,
        outcome: capture.outcome,
    };
    let note = Some(format!("after pick on scene {id}"));
    let (record, scene) = blocking(&state, move |r| {
        let scene = r
            .insert(NewScene { frame: capture.frame, captured_at_unix_ms: unix_ms_now(), note })
            .map_err(ApiError::internal)?;
        let record = PickRecord { next_scene_id: Some(scene.id), ..record };
        if !r.add_pick(record.clone()).map_err(ApiError::internal)? {
            return Err(unprocessable("unknown_scene", format!("scene {id} was deleted")));
        }
        Ok((record, scene))
    })
    .await?;
    state.publish(SceneEvent::Created { scene: scene.clone() });
    state.publish(SceneEvent::Picked { pick: record.clone() });
    Ok((StatusCode::CREATED, Json(PickReply { pick: record, scene })).into_response())
}

/// `GET picks` items.
#[derive(Debug, Serialize)]
pub(crate) struct Picks {
    picks: Vec<PickRecord>,
}

pub(crate) async fn list_picks(
    State(state): State<AppState>,
    params: Result<Query<PageParams>, QueryRejection>,
) -> Result<Json<Paged<Picks>>, ApiError> {
    let (offset, limit) = page_bounds(params)?;
    let page =
        blocking(&state, move |r| r.picks(offset, limit).map_err(ApiError::internal)).await?;
    let items = Picks { picks: page.picks };
    Ok(Json(Paged { items, total: page.total, offset, limit }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(score: f64, z_cam: f64, visib: Option<f64>) -> ObjectPose {
        ObjectPose {
            obj_id: 1,
            cam_r_obj: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            cam_t_obj_m: [0.0, 0.0, z_cam],
            score,
            symmetric: false,
            visib_fract: visib,
            source: PoseSource::External,
        }
    }

    #[test]
    fn rule_prefers_score_then_topmost_and_skips_occluded() {
        // Camera looking down: base z = 1 − cam z.
        let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let config = PickConfig {
            base_t_cam: Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.0), flip),
            ..PickConfig::default()
        };
        let r = PoseResults::new(vec![
            pose(0.8, 0.7, None),
            pose(0.8, 0.6, Some(0.9)),
            pose(0.95, 0.5, Some(0.2)),
            pose(f64::NAN, 0.4, None),
        ]);
        let p = choose_next_pick(5, &r, &config).unwrap();
        assert_eq!(p.instance, 1, "tie on score → topmost; 2 is occluded; 3 has no score");
        assert!((p.base_t_obj.t_m[2] - 0.4).abs() < 1e-12);
        // Pre-grasp 10 cm back along the grasp z, which points down in the base frame.
        assert!((p.base_t_pregrasp.t_m[2] - 0.5).abs() < 1e-12, "{:?}", p.base_t_pregrasp);
        let none = PoseResults::new(vec![pose(0.9, 0.5, Some(0.1))]);
        assert!(choose_next_pick(5, &none, &config).is_none());
    }
}
