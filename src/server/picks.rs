//! The pick loop of the API (DESIGN.md §7 "next pick", "pick feedback → incremental
//! update"; the paper's incremental MoPR re-estimates after every pick):
//!
//! 1. `GET next-pick` chooses a pose of the newest scene's results with the pick policy of
//!    [`crate::picking`] ([`crate::picking::choose_next_pick`]) and returns it in the robot base frame
//!    (`base_T_cam` from the config) with the part's grasp and pre-grasp poses;
//! 2. the robot picks and reports it with `POST picks` (the object position it picked, or the
//!    results instance); the server asks the camera to act the pick out (the sim camera
//!    removes the instance and re-settles the rest; a real camera only observes), captures
//!    the next scene from the first frame after the pick and records the pick;
//!
//! Picks run one at a time: a second `POST picks` while one is under way is refused up front
//! (429 `camera_busy` with `Retry-After`), before the camera does anything. Once the camera
//! has taken a pick, the pick is recorded and announced whatever happens to the request (a
//! timeout, a dropped connection): that part runs detached from it, and a retry with the same
//! `Idempotency-Key` gets its result instead of a second pick (issue #16 items 1, 2, 7);
//! 3. the reasoning worker ([`super::reasoner`]) fills the new scene's results slot (SSE
//!    `poses_ready`), and the loop goes on; the robot reports each grasp's outcome with
//!    `POST picks/{id}/result` ([`super::feedback`]).

use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::HeaderMap;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::{Deserialize, Serialize};

use super::error::ErrorChain;
use super::handlers::{
    blocking, created, json_object, page_bounds, path_id, read_body, scene_missing, PageParams,
    Paged,
};
use super::idempotency::{request_key, Begun};
use super::repo::{captured_scene, SceneSummary};
use super::{ApiError, AppState, SceneEvent};
use crate::camera::{CameraError, Frame, PickOutcome, PickRefusal, PickRequest, PickTarget};
use crate::config::PickConfig;
use crate::picking::{
    instance_cam_t_obj_m, NextPick, PickingError, PoseJson, PositionFrame, RejectReason,
};
use crate::results::{ObjectPose, PoseResults, ReasoningDiagnostics, UnposedInstance};
use crate::store::{now_unix_ms, Pick, SceneId};

/// Errors of the camera-side half of a pick.
#[derive(Debug, thiserror::Error)]
pub enum CameraControlError {
    /// The camera refused or failed the pick.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// The camera is acting out another pick; nothing was done.
    #[error("the camera is busy with another pick")]
    Busy,
    /// The camera thread did not take the pick within the wait; nothing was done.
    #[error("the camera did not take the pick in time")]
    NotTaken,
    /// The camera thread is gone.
    #[error("camera control unavailable: {0}")]
    Unavailable(String),
}

/// What the camera did for a pick and the first frame after it.
#[derive(Debug, Clone)]
pub struct PickCapture {
    /// The camera's account of the pick; `None` when it only observes.
    pub outcome: Option<PickOutcome>,
    /// The first frame read after the pick; `None` when none came within the wait (the pick
    /// happened all the same and is recorded without a next scene).
    pub frame: Option<Frame>,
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
    /// Acts `pick` out and returns the first frame after it (blocking). An error means the
    /// camera did nothing: once it has acted a pick out, the result is `Ok`.
    ///
    /// # Errors
    /// See [`CameraControlError`].
    fn pick_and_capture(&self, pick: CameraPick) -> Result<PickCapture, CameraControlError>;
}

/// `GET next-pick`: the scene and the chosen pick ([`crate::picking::choose_next_pick`]).
#[derive(Debug, Serialize)]
pub(crate) struct NextPickReply {
    /// The scene the pose belongs to (report it back in `POST picks`).
    scene_id: SceneId,
    #[serde(flatten)]
    pick: NextPick,
}

/// The HTTP answer to a policy error about scene `id`.
fn picking_error(id: SceneId, e: &PickingError) -> ApiError {
    match *e {
        PickingError::NothingPickable { .. } => {
            ApiError::Conflict { code: "nothing_pickable", message: format!("scene {id}: {e}") }
        }
        PickingError::UnknownInstance { instance, poses } => unprocessable(
            "unknown_instance",
            format!("scene {id} has {poses} poses, no instance {instance}"),
        ),
        PickingError::NonFinitePosition => ApiError::BadRequest { message: e.to_string() },
    }
}

pub(crate) fn pick_config(state: &AppState) -> PickConfig {
    state.inner.pick.get().map(|w| w.config.clone()).unwrap_or_default()
}

pub(crate) async fn next_pick(
    State(state): State<AppState>,
) -> Result<Json<NextPickReply>, ApiError> {
    let config = pick_config(&state);
    let library = state.reasoner().map(|r| r.library()).unwrap_or_default();
    let shared = state.clone();
    blocking(&state, move |r| {
        let id =
            r.latest_id()?.ok_or_else(|| ApiError::NotFound { what: "captured scene".into() })?;
        let poses = r.shared_pose_results(id)?.ok_or(ApiError::NoPoseResults { scene_id: id })?;
        let pick = shared
            .inner
            .policy_cache
            .next_pick(&poses, &library, &config.policy)
            .map_err(|e| picking_error(id, &e))?;
        Ok(Json(NextPickReply { scene_id: id, pick }))
    })
    .await
}

/// `GET scenes/{id}/poses`: the results, and per pose the next-pick policy's verdict (what
/// the dashboard's table shows).
#[derive(Debug, Serialize)]
pub(crate) struct ScenePoses {
    scene_id: SceneId,
    schema_version: u32,
    objects: Vec<ObjectPose>,
    /// Per object (same order): `null` for the next pick, else why it is not
    /// ([`crate::picking::RejectReason`]; `outranked` = pickable, ranked lower).
    not_picked_because: Vec<Option<RejectReason>>,
    unposed: Vec<UnposedInstance>,
    doubtful: Vec<u32>,
    diagnostics: Option<ReasoningDiagnostics>,
}

fn scene_results(r: &dyn super::SceneRepository, id: SceneId) -> Result<PoseResults, ApiError> {
    shared_scene_results(r, id).map(|p| PoseResults::clone(&p))
}

/// The scene's results as the repository shares them; 404 for an unknown scene, 409 before
/// results exist (results exist only for stored scenes, so the scene is looked up only when
/// there are none).
fn shared_scene_results(
    r: &dyn super::SceneRepository,
    id: SceneId,
) -> Result<std::sync::Arc<PoseResults>, ApiError> {
    if let Some(p) = r.shared_pose_results(id)? {
        return Ok(p);
    }
    r.get(id)?.ok_or_else(|| scene_missing(id))?;
    Err(ApiError::NoPoseResults { scene_id: id })
}

pub(crate) async fn scene_poses(
    State(state): State<AppState>,
    id: Result<Path<SceneId>, PathRejection>,
) -> Result<Json<ScenePoses>, ApiError> {
    let id = path_id(id)?;
    let config = pick_config(&state);
    let library = state.reasoner().map(|r| r.library()).unwrap_or_default();
    let shared = state.clone();
    blocking(&state, move |r| {
        let p = shared_scene_results(r, id)?;
        let verdicts = shared.inner.policy_cache.verdicts(&p, &library, &config.policy);
        Ok(Json(ScenePoses {
            scene_id: id,
            schema_version: p.schema_version,
            objects: p.objects.clone(),
            not_picked_because: verdicts.as_ref().clone(),
            unposed: p.unposed.clone(),
            doubtful: p.doubtful.clone(),
            diagnostics: p.diagnostics.clone(),
        }))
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
        let base_t_obj = PoseJson::from_isometry(&config.policy.base_t_obj(&pose));
        Ok(Json(OnePose { scene_id: id, instance: index, pose, base_t_obj }))
    })
    .await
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
    /// The pick's id for `POST picks/{id}/result` (`SCENE-INDEX`).
    pick_id: String,
    pick: Pick,
    /// The scene captured after the pick; `null` when no frame came in time (or it could not
    /// be stored): the pick is recorded all the same.
    scene: Option<SceneSummary>,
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
    let id = body.scene_id;
    let position = |cam: [f64; 3]| PickTarget::CameraPosition {
        cam_t_obj_m: cam,
        tolerance_m: config.match_tolerance_m,
    };
    let (target, instance, cam, observe) = if let Some(i) = body.sim_instance {
        (PickTarget::SimInstance { index: i as usize }, Some(i), None, false)
    } else if let Some(i) = body.instance {
        let results = results.ok_or(ApiError::NoPoseResults { scene_id: id })?;
        let cam = instance_cam_t_obj_m(results, i).map_err(|e| picking_error(id, &e))?;
        (position(cam), Some(i), Some(cam), true)
    } else {
        let p = body.position_m.unwrap_or_default();
        let cam = config.policy.cam_position(p, body.frame).map_err(|e| picking_error(id, &e))?;
        (position(cam), None, Some(cam), true)
    };
    let request = body.success.then_some(PickRequest { target });
    Ok(Planned {
        pick: CameraPick { request, observe_if_unsupported: observe },
        instance,
        cam_t_obj_m: cam,
    })
}

fn camera_error(e: CameraControlError, retry_after_s: u64) -> ApiError {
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
        CameraControlError::Busy => ApiError::CameraBusy { retry_after_s },
        CameraControlError::NotTaken => ApiError::CameraNotReady { retry_after_s },
        other => ApiError::internal(other),
    }
}

/// Seconds a client should wait before retrying a pick the camera could not take now.
fn pick_retry_after_s(config: &PickConfig) -> u64 {
    config.frame_timeout.as_secs_f64().ceil().max(1.0) as u64
}

pub(crate) async fn post_pick(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let raw = read_body(body)?;
    let body: PickBody = json_object(&raw, "pick body")?;
    let wiring = state.inner.pick.get().cloned().ok_or(ApiError::CameraUnavailable)?;
    let retry_after_s = pick_retry_after_s(&wiring.config);
    let key = request_key(&headers)?;
    let ticket = match state.inner.idempotency.begin("picks", key, &raw).await? {
        Begun::Answered(r) => return Ok(r),
        Begun::Run(t) => t,
    };
    // One pick at a time, refused up front: a queued pick would wait on another's re-settle
    // and could be acted out after its client gave up.
    let permit = state
        .inner
        .pick_gate
        .clone()
        .try_acquire_owned()
        .map_err(|_| ApiError::CameraBusy { retry_after_s })?;
    // Detached: once the camera acts the pick out, recording it does not depend on the request.
    let task = tokio::spawn(async move {
        let _permit = permit;
        let outcome = run_pick(&state, &wiring, &body, retry_after_s).await;
        match outcome {
            Ok(reply) => {
                let stored = created(&reply);
                if let Some(t) = ticket {
                    t.finish(&stored);
                }
                stored.response(false)
            }
            Err(e) => e.into_response(),
        }
    });
    task.await.map_err(ApiError::internal)
}

/// Validates a pick, has the camera act it out, records it with the scene after it.
async fn run_pick(
    state: &AppState,
    wiring: &super::PickWiring,
    body: &PickBody,
    retry_after_s: u64,
) -> Result<PickReply, ApiError> {
    let config = wiring.config.clone();
    let id = body.scene_id;
    let results = blocking(state, move |r| {
        if r.get(id)?.is_none() {
            return Err(unprocessable("unknown_scene", format!("scene {id} does not exist")));
        }
        // The scene after the pick must fit: refuse before the camera acts (507).
        r.ensure_room_for_scene()?;
        Ok(r.pose_results(id)?)
    })
    .await?;
    let planned = plan(body, results.as_ref(), &config)?;
    let camera = wiring.camera.clone();
    let capture = tokio::task::spawn_blocking(move || camera.pick_and_capture(planned.pick))
        .await
        .map_err(ApiError::internal)?
        .map_err(|e| camera_error(e, retry_after_s))?;
    // The camera acted: from here on the pick is recorded, whatever else fails.
    let record = Pick {
        scene_id: id,
        time_unix_ms: now_unix_ms(),
        success: body.success,
        instance: planned.instance,
        cam_t_obj_m: planned.cam_t_obj_m,
        next_scene_id: None,
        outcome: capture.outcome,
        feedback: None,
    };
    let note = Some(format!("after pick on scene {id}"));
    let frame = capture.frame;
    let for_reasoner = state.reasoner().and(frame.clone());
    let (record, scene, index) = blocking(state, move |r| {
        let scene = match frame.map(|f| r.insert(captured_scene(f, note))) {
            Some(Ok(s)) => Some(s),
            Some(Err(e)) => {
                tracing::error!(
                    "pick on scene {id} acted out; the scene after it could not be stored \
                     ({}): recording the pick without it",
                    ErrorChain(&e)
                );
                None
            }
            None => {
                tracing::warn!(
                    "pick on scene {id}: no camera frame after it; recorded without a next scene"
                );
                None
            }
        };
        let record = Pick { next_scene_id: scene.as_ref().map(|s| s.id), ..record };
        // Picks run one at a time, so the index is the list's length before this one.
        let index = r.scene_picks(id)?.len();
        match r.add_pick(record.clone()) {
            Ok(true) => Ok((record, scene, index)),
            Ok(false) => {
                tracing::error!(
                    "pick acted out but not recorded: scene {id} was deleted meanwhile: {record:?}"
                );
                Err(unprocessable("unknown_scene", format!("scene {id} was deleted")))
            }
            Err(e) => {
                tracing::error!("pick acted out but not recorded (the store failed): {record:?}");
                Err(ApiError::from(e))
            }
        }
    })
    .await?;
    if let Some(scene) = &scene {
        state.publish(SceneEvent::Created { scene: scene.clone() });
        if let (Some(reasoner), Some(frame)) = (state.reasoner(), for_reasoner) {
            reasoner.submit(scene.id, frame, true);
        }
    }
    state.publish(SceneEvent::Picked { pick: record.clone() });
    Ok(PickReply { pick_id: super::feedback::pick_id(id, index), pick: record, scene })
}

/// `GET picks` items.
#[derive(Debug, Serialize)]
pub(crate) struct Picks {
    picks: Vec<Pick>,
}

pub(crate) async fn list_picks(
    State(state): State<AppState>,
    params: Result<Query<PageParams>, QueryRejection>,
) -> Result<Json<Paged<Picks>>, ApiError> {
    let (offset, limit) = page_bounds(params)?;
    let page = blocking(&state, move |r| Ok(r.picks(offset, limit)?)).await?;
    let items = Picks { picks: page.picks };
    Ok(Json(Paged { items, total: page.total, offset, limit }))
}
