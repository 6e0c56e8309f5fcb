//! Pose overlays (issue 15 item 6): `GET scenes/{id}/overlay.png` draws a scene's pose
//! results on its stored colour image; `GET live/overlay.png` draws the newest posed scene's
//! results on the live colour frame (the tote as it is now, with the poses last reasoned).
//!
//! The drawing is [`crate::render::overlay`] (contours coloured by score, doubtful poses
//! magenta, the next pick thick with its grasp axis); this module only maps a scene's
//! [`PoseResults`] and the next-pick policy's choice to its inputs and serves the PNG.
//! Meshes come from the reasoning worker's prepared parts: a pose of a part the worker does
//! not know (or with no worker) is not outlined.
//!
//! `?layer=masks` draws the instance masks the scene was reasoned with under the contours
//! (issue #17: the camera's, or the segmenter's; [`super::segmenting`]), unposed instances
//! included. The worker keeps them in memory for its last
//! [`super::segmenting::RECENT_MASKS`] scenes; an older scene's mask layer is 404.
//!
//! Errors follow [`super::error`]: an unknown scene is 404 `not_found`, a scene without
//! results (or no posed scene for the live overlay) 409 `no_pose_results`, no live frame 503.

use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{header, HeaderName, HeaderValue};
use axum::response::{IntoResponse, Response};
use image::RgbImage;

use super::handlers::{bad_query, blocking, path_id, scene_missing};
use super::images::ImageError;
use super::reasoner::PartMeshes;
use super::repo::SceneRepository;
use super::{ApiError, AppState};
use crate::bop::png::{encode_rgb_png, FAST_PNG_COMPRESSION};
use crate::camera::Frame;
use crate::geometry::InstanceId;
use crate::picking::{PartLibrary, PickPolicy};
use crate::render::overlay::{
    draw_mask_layer, draw_pose_overlay, GraspMarker, OverlayObject, OverlayStyle,
    DEFAULT_GRASP_AXIS_LENGTH_M, MASK_LAYER_ALPHA,
};
use crate::render::Renderer;
use crate::results::PoseResults;
use crate::store::SceneId;

/// Newest scenes searched for pose results by `GET live/overlay.png` (the newest scene may
/// still be reasoned about; an older one's poses are the latest there are).
pub const LIVE_POSE_SCAN: usize = 8;
/// Header naming the scene whose poses an overlay shows.
pub const POSES_SCENE_HEADER: &str = "x-glint-poses-scene";

/// `?layer=`: what is drawn under the pose contours.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OverlayLayer {
    /// The colour image only.
    #[default]
    Image,
    /// The instance masks over the colour image.
    Masks,
}

/// The query of the overlay routes.
#[derive(Debug, Clone, Copy, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OverlayQuery {
    /// The layer under the contours.
    #[serde(default)]
    pub layer: OverlayLayer,
}

/// What an overlay needs besides the image: the part meshes, the pick policy and library.
#[derive(Clone)]
struct OverlayContext {
    meshes: std::sync::Arc<PartMeshes>,
    policy: PickPolicy,
    library: std::sync::Arc<PartLibrary>,
}

impl OverlayContext {
    fn of(state: &AppState) -> Self {
        let reasoner = state.reasoner();
        Self {
            meshes: reasoner.map(|r| r.meshes()).unwrap_or_default(),
            policy: super::picks::pick_config(state).policy,
            library: reasoner.map(|r| r.library()).unwrap_or_default(),
        }
    }

    /// `frame`'s colour image (with `masks` tinted, when given) with `results` drawn on it,
    /// as PNG.
    fn png(
        &self,
        frame: &Frame,
        masks: Option<&[InstanceId]>,
        results: &PoseResults,
    ) -> Result<Vec<u8>, ApiError> {
        let k = frame.color_intrinsics.pinhole;
        let mut img =
            RgbImage::from_raw(k.width, k.height, frame.rgb.clone()).ok_or_else(|| {
                ApiError::internal(ImageError::Size {
                    what: "rgb",
                    len: frame.rgb.len(),
                    width: k.width,
                    height: k.height,
                })
            })?;
        if let Some(m) = masks {
            draw_mask_layer(&mut img, m, MASK_LAYER_ALPHA);
        }
        let chosen = self.policy.choose(results, &self.library).ok();
        let next = chosen.as_ref().map(|c| c.instance as usize);
        let objects: Vec<OverlayObject<'_>> = results
            .objects
            .iter()
            .enumerate()
            .filter_map(|(i, o)| {
                let mesh = self.meshes.get(&o.obj_id)?;
                let doubtful = results.doubtful.iter().any(|&d| d as usize == i);
                Some(OverlayObject {
                    mesh,
                    cam_t_obj: o.cam_t_obj(),
                    style: if doubtful {
                        OverlayStyle::Doubtful
                    } else {
                        OverlayStyle::Scored(o.score)
                    },
                    next_pick: Some(i) == next,
                })
            })
            .collect();
        let grasp = chosen.and_then(|c| {
            let o = results.objects.get(c.instance as usize)?;
            Some(GraspMarker {
                cam_t_grasp: o.cam_t_obj() * c.obj_t_grasp,
                axis_length_m: DEFAULT_GRASP_AXIS_LENGTH_M,
            })
        });
        draw_pose_overlay(&mut img, &k, &objects, grasp.as_ref(), &mut Renderer::new())
            .map_err(ApiError::internal)?;
        encode_rgb_png(k.width, k.height, img.as_raw(), FAST_PNG_COMPRESSION)
            .map_err(|e| ApiError::internal(ImageError::Encode(e)))
    }
}

fn overlay_response(bytes: Vec<u8>, poses_scene: SceneId) -> Response {
    let mut r = ([(header::CONTENT_TYPE, "image/png"), (header::CACHE_CONTROL, "no-store")], bytes)
        .into_response();
    if let Ok(v) = HeaderValue::from_str(&poses_scene.to_string()) {
        r.headers_mut().insert(HeaderName::from_static(POSES_SCENE_HEADER), v);
    }
    r
}

/// Scene `id`'s masks when the layer asks for them.
fn layer_masks(
    state: &AppState,
    layer: OverlayLayer,
    id: SceneId,
) -> Result<Option<std::sync::Arc<Vec<InstanceId>>>, ApiError> {
    if layer != OverlayLayer::Masks {
        return Ok(None);
    }
    let masks = state.reasoner().and_then(|r| r.masks(id)).map(|(_, m)| m);
    masks.map(Some).ok_or_else(|| ApiError::NotFound {
        what: format!(
            "instance masks of scene {id} (the worker keeps those of its last {} reasoned \
             scenes)",
            super::segmenting::RECENT_MASKS
        ),
    })
}

/// `GET scenes/{id}/overlay.png[?layer=masks]`.
pub(crate) async fn scene_overlay(
    State(state): State<AppState>,
    id: Result<Path<SceneId>, PathRejection>,
    q: Result<Query<OverlayQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    let id = path_id(id)?;
    let Query(q) = q.map_err(bad_query)?;
    let ctx = OverlayContext::of(&state);
    let masks = layer_masks(&state, q.layer, id)?;
    let bytes = blocking(&state, move |r| {
        let frame = r.frame(id)?.ok_or_else(|| scene_missing(id))?;
        let results = r.pose_results(id)?.ok_or(ApiError::NoPoseResults { scene_id: id })?;
        ctx.png(&frame, masks.as_deref().map(Vec::as_slice), &results)
    })
    .await?;
    Ok(overlay_response(bytes, id))
}

/// The newest of the [`LIVE_POSE_SCAN`] newest scenes that has pose results.
fn newest_posed(r: &dyn SceneRepository) -> Result<(SceneId, PoseResults), ApiError> {
    let page = r.list(0, LIVE_POSE_SCAN)?;
    for s in page.scenes.iter().filter(|s| s.has_poses) {
        if let Some(p) = r.pose_results(s.id)? {
            return Ok((s.id, p));
        }
    }
    let newest = page.scenes.first().map(|s| s.id);
    Err(newest.map_or_else(
        || ApiError::NotFound { what: "captured scene".into() },
        |scene_id| ApiError::NoPoseResults { scene_id },
    ))
}

/// `GET live/overlay.png[?layer=masks]` (the masks of the scene whose poses are shown).
pub(crate) async fn live_overlay(
    State(state): State<AppState>,
    q: Result<Query<OverlayQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(q) = q.map_err(bad_query)?;
    let frame = state.inner.live.latest().ok_or(ApiError::NoFrame)?;
    let ctx = OverlayContext::of(&state);
    let st = state.clone();
    let (bytes, id) = blocking(&state, move |r| {
        let (id, results) = newest_posed(r)?;
        let masks = layer_masks(&st, q.layer, id)?;
        Ok((ctx.png(&frame, masks.as_deref().map(Vec::as_slice), &results)?, id))
    })
    .await?;
    Ok(overlay_response(bytes, id))
}
