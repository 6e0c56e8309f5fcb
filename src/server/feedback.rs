//! `POST /api/v1/picks/{id}/result` (issue 15 item 4): the robot says whether a grasp held.
//! The feedback is stored with the pick ([`crate::store::PickFeedback`]) and announced (SSE
//! `pick_result`). A failure makes the pose at the failed grasp doubtful: it is marked in the
//! newest scene's results if they are already there, and in the next results the worker
//! writes ([`super::reasoner::Reasoner::doubt`]), so `next-pick` does not offer the same
//! grasp again (reason `doubtful`). Pick ids are `SCENE-INDEX`: the scene the pick was planned
//! on and its index in that scene's picks (`POST picks` answers it as `pick_id`).

use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, PathRejection};
use axum::extract::{Path, State};
use axum::Json;
use serde::{Deserialize, Serialize};

use super::handlers::{blocking, json_object, read_body};
use super::reasoner::mark_doubtful;
use super::{ApiError, AppState, SceneEvent};
use crate::store::{now_unix_ms, GraspResult, Pick, PickFeedback, SceneId};

/// Separator of a pick id's scene and index.
pub const PICK_ID_SEPARATOR: char = '-';

/// The id of pick `index` of scene `scene`.
pub fn pick_id(scene: SceneId, index: usize) -> String {
    format!("{}{PICK_ID_SEPARATOR}{index}", scene.0)
}

/// Parses a pick id.
///
/// # Errors
/// A 400 saying what a pick id looks like.
pub fn parse_pick_id(id: &str) -> Result<(SceneId, usize), ApiError> {
    let bad = || ApiError::BadRequest {
        message: format!(
            "pick id `{id}` is not SCENE{PICK_ID_SEPARATOR}INDEX (the `pick_id` of POST picks)"
        ),
    };
    let (s, i) = id.split_once(PICK_ID_SEPARATOR).ok_or_else(bad)?;
    let scene = s.parse::<u64>().map_err(|_| bad())?;
    let index = i.parse::<usize>().map_err(|_| bad())?;
    Ok((SceneId(scene), index))
}

/// The body: `{"result": "success" | "failure"}`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedbackBody {
    /// Whether the grasp held.
    pub result: GraspResult,
}

/// The answer.
#[derive(Debug, Serialize)]
pub(crate) struct FeedbackReply {
    pick_id: String,
    pick: Pick,
    /// The scene whose stored results now mark the pose doubtful, if any yet.
    marked_doubtful_in: Option<SceneId>,
}

pub(crate) async fn post_result(
    State(state): State<AppState>,
    id: Result<Path<String>, PathRejection>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<FeedbackReply>, ApiError> {
    let id = id
        .map(|Path(p)| p)
        .map_err(|_| ApiError::BadRequest { message: "pick id missing from the path".into() })?;
    let (scene, index) = parse_pick_id(&id)?;
    let raw = read_body(body)?;
    let body: FeedbackBody = json_object(&raw, "pick result body")?;
    let feedback = PickFeedback { result: body.result, time_unix_ms: now_unix_ms() };
    let (pick, marked) = blocking(&state, move |r| {
        let pick = r.set_pick_feedback(scene, index, feedback)?.ok_or_else(|| {
            ApiError::NotFound { what: format!("pick {}", pick_id(scene, index)) }
        })?;
        let mut marked = None;
        if let (GraspResult::Failure, Some(at)) = (body.result, pick.cam_t_obj_m) {
            // The newest results, when already there; the worker marks the next ones.
            if let Some(latest) = r.latest_id()? {
                if let Some(mut results) = r.pose_results(latest)? {
                    if mark_doubtful(&mut results, &[at]) && r.set_pose_results(latest, results)? {
                        marked = Some(latest);
                    }
                }
            }
        }
        Ok((pick, marked))
    })
    .await?;
    if let (GraspResult::Failure, Some(at), Some(reasoner)) =
        (body.result, pick.cam_t_obj_m, state.reasoner())
    {
        reasoner.doubt(at);
    }
    let pick_id = pick_id(scene, index);
    state.publish(SceneEvent::PickResult { pick_id: pick_id.clone(), pick: pick.clone() });
    Ok(Json(FeedbackReply { pick_id, pick, marked_doubtful_in: marked }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pick_ids_round_trip_and_bad_ones_are_refused() {
        assert_eq!(parse_pick_id(&pick_id(SceneId(12), 3)).unwrap(), (SceneId(12), 3));
        for bad in ["12", "a-1", "12-", "-3", "12-x", "12-1-2"] {
            assert!(parse_pick_id(bad).is_err(), "{bad}");
        }
    }
}
