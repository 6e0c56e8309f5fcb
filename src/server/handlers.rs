//! Route handlers (the pick loop's are in [`super::picks`]). Blocking work (repository calls, PNG encoding, tar building) runs on
//! tokio's blocking pool through [`blocking`].

use std::convert::Infallible;
use std::time::Instant;

use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::Json;
use futures_util::stream::Stream;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use tokio::sync::broadcast::error::RecvError;

use super::export::bop_tar;
use super::idempotency::{request_key, Begun, Stored};
use super::images::{depth_colormap_png, rgb_png};
use super::live::LiveStatus;
use super::metrics::StoreFigures;
use super::repo::{CaptureError, CaptureRequest, SceneRepository};
use super::{ApiError, AppState, SceneEvent, OPENAPI_JSON};
use crate::store::export::SceneMeta;
use crate::store::SceneId;

/// Default page size of `GET scenes`.
pub const DEFAULT_PAGE_LIMIT: usize = 50;
/// Largest page size of `GET scenes`.
pub const MAX_PAGE_LIMIT: usize = 500;
/// Smallest thumbnail width accepted by `max_width`, px.
pub const MIN_THUMB_WIDTH: u32 = 8;

const INDEX_HTML: &str = include_str!("../../web/index.html");
const APP_JS: &str = include_str!("../../web/app.js");
const STYLE_CSS: &str = include_str!("../../web/style.css");

type ApiResult<T> = Result<T, ApiError>;

/// Runs `f` with the repository on the blocking pool.
pub(crate) async fn blocking<T, F>(state: &AppState, f: F) -> ApiResult<T>
where
    T: Send + 'static,
    F: FnOnce(&dyn SceneRepository) -> ApiResult<T> + Send + 'static,
{
    let repo = state.inner.repo.clone();
    tokio::task::spawn_blocking(move || f(repo.as_ref())).await.map_err(ApiError::internal)?
}

pub(crate) fn path_id(p: Result<Path<SceneId>, PathRejection>) -> ApiResult<SceneId> {
    p.map(|Path(id)| id).map_err(|_| ApiError::BadRequest {
        message: "scene id must be a non-negative integer".into(),
    })
}

pub(crate) fn bad_query(e: QueryRejection) -> ApiError {
    ApiError::BadRequest { message: format!("invalid query: {}", e.body_text()) }
}

pub(crate) fn scene_missing(id: SceneId) -> ApiError {
    ApiError::NotFound { what: format!("scene {id}") }
}

fn static_text(content_type: &'static str, body: &'static str) -> Response {
    ([(header::CONTENT_TYPE, content_type)], body).into_response()
}

fn png(bytes: Vec<u8>) -> Response {
    ([(header::CONTENT_TYPE, "image/png"), (header::CACHE_CONTROL, "no-store")], bytes)
        .into_response()
}

pub(crate) async fn index() -> Response {
    static_text("text/html; charset=utf-8", INDEX_HTML)
}

pub(crate) async fn app_js() -> Response {
    static_text("text/javascript; charset=utf-8", APP_JS)
}

pub(crate) async fn style_css() -> Response {
    static_text("text/css; charset=utf-8", STYLE_CSS)
}

pub(crate) async fn openapi() -> Response {
    static_text("application/json", OPENAPI_JSON)
}

/// `GET /api/v1/health`.
#[derive(Debug, Serialize)]
pub(crate) struct Health {
    status: &'static str,
    version: &'static str,
}

pub(crate) async fn health() -> Json<Health> {
    Json(Health { status: "ok", version: env!("CARGO_PKG_VERSION") })
}

#[derive(Debug, Serialize)]
pub(crate) struct StoreStatus {
    scenes: usize,
    bytes: u64,
}

/// `GET /api/v1/status`.
#[derive(Debug, Serialize)]
pub(crate) struct Status {
    version: &'static str,
    uptime_s: f64,
    camera: LiveStatus,
    store: StoreStatus,
    /// The reasoning worker (`null` when the daemon runs none).
    reasoning: Option<super::reasoner::ReasoningStatus>,
}

async fn store_figures(state: &AppState) -> ApiResult<StoreFigures> {
    blocking(state, |r| {
        let total = r.list(0, 0)?.total;
        let bytes = r.size_bytes()?;
        Ok(StoreFigures { scenes: total, bytes })
    })
    .await
}

pub(crate) async fn status(State(state): State<AppState>) -> ApiResult<Json<Status>> {
    let s = store_figures(&state).await?;
    Ok(Json(Status {
        version: env!("CARGO_PKG_VERSION"),
        uptime_s: state.inner.started.elapsed().as_secs_f64(),
        camera: state.inner.live.status(Instant::now()),
        store: StoreStatus { scenes: s.scenes, bytes: s.bytes },
        reasoning: state.reasoner().map(|r| r.status()),
    }))
}

pub(crate) async fn metrics(State(state): State<AppState>) -> Response {
    let camera = state.inner.live.status(Instant::now());
    // A failing store leaves its gauges out rather than failing the scrape.
    let store = store_figures(&state).await.ok();
    let mut text = state.inner.metrics.render(&camera, store);
    if let Some(r) = state.reasoner() {
        text.push_str(&r.metrics_text());
    }
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")], text).into_response()
}

/// The body bytes, or 413 / 400.
pub(crate) fn read_body(body: Result<Bytes, BytesRejection>) -> ApiResult<Bytes> {
    body.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::PayloadTooLarge
        } else {
            ApiError::BadRequest { message: "unreadable request body".into() }
        }
    })
}

/// Parses a JSON object body into `T`. serde would also take a JSON array for a struct
/// (its fields in order): `[9, true, null]` is not a pick, so anything but an object is a 400.
///
/// # Errors
/// 400 naming `what`.
pub(crate) fn json_object<T: DeserializeOwned>(body: &[u8], what: &str) -> ApiResult<T> {
    if body.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
        return Err(ApiError::BadRequest { message: format!("{what} must be a JSON object") });
    }
    serde_json::from_slice(body)
        .map_err(|e| ApiError::BadRequest { message: format!("invalid {what}: {e}") })
}

/// A 201 with `value` as JSON, as an [`Stored`] result (for `Idempotency-Key` replays).
pub(crate) fn created<T: Serialize>(value: &T) -> Stored {
    // The records serialize infallibly (no maps with non-string keys, no failing impls).
    Stored {
        status: StatusCode::CREATED,
        body: serde_json::to_vec(value).unwrap_or_default().into(),
    }
}

pub(crate) async fn capture(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult<Response> {
    let body = read_body(body)?;
    let request: CaptureRequest = if body.iter().all(u8::is_ascii_whitespace) {
        CaptureRequest::default()
    } else {
        json_object(&body, "capture body")?
    };
    let key = request_key(&headers)?;
    let ticket = match state.inner.idempotency.begin("capture", key, &body).await? {
        Begun::Answered(r) => return Ok(r),
        Begun::Run(t) => t,
    };
    // Detached from the request: one that times out (408) or whose client goes away still
    // stores the scene, announces it on the event stream and keeps its result for a retry
    // with the same key.
    let task = tokio::spawn(async move {
        let run = async {
            let trigger = state.inner.capture.clone();
            let scene = tokio::task::spawn_blocking(move || trigger.capture(request))
                .await
                .map_err(ApiError::internal)?
                .map_err(|e| match e {
                    CaptureError::NoFrame => ApiError::NoFrame,
                    CaptureError::Repo(e) => ApiError::from(e),
                })?;
            state.publish(SceneEvent::Created { scene: scene.clone() });
            let stored = created(&scene);
            if let Some(t) = ticket {
                t.finish(&stored);
            }
            Ok::<_, ApiError>(stored.response(false))
        };
        run.await.unwrap_or_else(IntoResponse::into_response)
    });
    task.await.map_err(ApiError::internal)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ImageParams {
    max_width: Option<u32>,
}

fn thumb_width(p: &ImageParams) -> ApiResult<Option<u32>> {
    match p.max_width {
        Some(w) if w < MIN_THUMB_WIDTH => Err(ApiError::BadRequest {
            message: format!("max_width must be at least {MIN_THUMB_WIDTH}"),
        }),
        w => Ok(w),
    }
}

async fn live_png(
    state: AppState,
    params: Result<Query<ImageParams>, QueryRejection>,
    depth: bool,
) -> ApiResult<Response> {
    let Query(p) = params.map_err(bad_query)?;
    let max_width = thumb_width(&p)?;
    let frame = state.inner.live.latest().ok_or(ApiError::NoFrame)?;
    let bytes = tokio::task::spawn_blocking(move || {
        if depth {
            depth_colormap_png(&frame, max_width)
        } else {
            rgb_png(&frame, max_width)
        }
    })
    .await
    .map_err(ApiError::internal)?
    .map_err(ApiError::internal)?;
    Ok(png(bytes))
}

pub(crate) async fn live_rgb(
    State(state): State<AppState>,
    params: Result<Query<ImageParams>, QueryRejection>,
) -> ApiResult<Response> {
    live_png(state, params, false).await
}

pub(crate) async fn live_depth(
    State(state): State<AppState>,
    params: Result<Query<ImageParams>, QueryRejection>,
) -> ApiResult<Response> {
    live_png(state, params, true).await
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct PageParams {
    offset: Option<usize>,
    limit: Option<usize>,
}

/// `offset` and `limit` of a paged list, checked.
pub(crate) fn page_bounds(
    params: Result<Query<PageParams>, QueryRejection>,
) -> ApiResult<(usize, usize)> {
    let Query(p) = params.map_err(bad_query)?;
    let offset = p.offset.unwrap_or(0);
    let limit = p.limit.unwrap_or(DEFAULT_PAGE_LIMIT);
    if limit == 0 || limit > MAX_PAGE_LIMIT {
        return Err(ApiError::BadRequest {
            message: format!("limit must be in 1..={MAX_PAGE_LIMIT}"),
        });
    }
    Ok((offset, limit))
}

/// A page of a list: the items under their own name, the total and the bounds.
#[derive(Debug, Serialize)]
pub(crate) struct Paged<T> {
    #[serde(flatten)]
    pub(crate) items: T,
    pub(crate) total: usize,
    pub(crate) offset: usize,
    pub(crate) limit: usize,
}

#[derive(Debug, Serialize)]
pub(crate) struct Scenes {
    scenes: Vec<super::SceneSummary>,
}

pub(crate) async fn list_scenes(
    State(state): State<AppState>,
    params: Result<Query<PageParams>, QueryRejection>,
) -> ApiResult<Json<Paged<Scenes>>> {
    let (offset, limit) = page_bounds(params)?;
    let page = blocking(&state, move |r| Ok(r.list(offset, limit)?)).await?;
    let items = Scenes { scenes: page.scenes };
    Ok(Json(Paged { items, total: page.total, offset, limit }))
}

pub(crate) async fn get_scene(
    State(state): State<AppState>,
    id: Result<Path<SceneId>, PathRejection>,
) -> ApiResult<Json<super::SceneSummary>> {
    let id = path_id(id)?;
    let s = blocking(&state, move |r| Ok(r.get(id)?)).await?;
    s.map(Json).ok_or_else(|| scene_missing(id))
}

pub(crate) async fn delete_scene(
    State(state): State<AppState>,
    id: Result<Path<SceneId>, PathRejection>,
) -> ApiResult<StatusCode> {
    let id = path_id(id)?;
    let gone = blocking(&state, move |r| Ok(r.delete(id)?)).await?;
    if !gone {
        return Err(scene_missing(id));
    }
    state.publish(SceneEvent::Deleted { id });
    Ok(StatusCode::NO_CONTENT)
}

async fn scene_png(
    state: AppState,
    id: Result<Path<SceneId>, PathRejection>,
    params: Result<Query<ImageParams>, QueryRejection>,
    depth: bool,
) -> ApiResult<Response> {
    let id = path_id(id)?;
    let Query(p) = params.map_err(bad_query)?;
    let max_width = thumb_width(&p)?;
    let bytes = blocking(&state, move |r| {
        let frame = r.frame(id)?.ok_or_else(|| scene_missing(id))?;
        let png =
            if depth { depth_colormap_png(&frame, max_width) } else { rgb_png(&frame, max_width) };
        png.map_err(ApiError::internal)
    })
    .await?;
    Ok(png(bytes))
}

pub(crate) async fn scene_rgb(
    State(state): State<AppState>,
    id: Result<Path<SceneId>, PathRejection>,
    params: Result<Query<ImageParams>, QueryRejection>,
) -> ApiResult<Response> {
    scene_png(state, id, params, false).await
}

pub(crate) async fn scene_depth(
    State(state): State<AppState>,
    id: Result<Path<SceneId>, PathRejection>,
    params: Result<Query<ImageParams>, QueryRejection>,
) -> ApiResult<Response> {
    scene_png(state, id, params, true).await
}

pub(crate) async fn scene_bop(
    State(state): State<AppState>,
    id: Result<Path<SceneId>, PathRejection>,
) -> ApiResult<Response> {
    let id = path_id(id)?;
    let tar = blocking(&state, move |r| {
        let summary = r.get(id)?.ok_or_else(|| scene_missing(id))?;
        let frame = r.frame(id)?.ok_or_else(|| scene_missing(id))?;
        let poses = r.pose_results(id)?;
        let picks = r.scene_picks(id)?;
        let scene = SceneMeta { id, captured_unix_ms: summary.captured_at_unix_ms };
        bop_tar(scene, &frame, poses.as_ref(), &picks).map_err(ApiError::internal)
    })
    .await?;
    let disposition = format!("attachment; filename=\"glint-scene-{id:06}.tar\"");
    Ok((
        [
            (header::CONTENT_TYPE, "application/x-tar".to_string()),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        tar,
    )
        .into_response())
}

pub(crate) async fn events(
    State(state): State<AppState>,
) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    let rx = state.subscribe();
    let shutdown = state.inner.shutdown_tx.subscribe();
    let stream = futures_util::stream::unfold((rx, shutdown), |(mut rx, mut stop)| async move {
        loop {
            if *stop.borrow() {
                return None;
            }
            let ev = tokio::select! {
                ev = rx.recv() => ev,
                _ = stop.changed() => return None,
            };
            let event = match ev {
                Ok(e) => {
                    let name = match e {
                        SceneEvent::Created { .. } => "scene_created",
                        SceneEvent::Deleted { .. } => "scene_deleted",
                        SceneEvent::Picked { .. } => "pick",
                        SceneEvent::PosesReady { .. } => "poses_ready",
                        SceneEvent::PickResult { .. } => "pick_result",
                    };
                    match Event::default().event(name).json_data(&e) {
                        Ok(ev) => ev,
                        Err(_) => continue,
                    }
                }
                Err(RecvError::Lagged(n)) => Event::default().event("lagged").data(n.to_string()),
                Err(RecvError::Closed) => return None,
            };
            return Some((Ok(event), (rx, stop)));
        }
    });
    Sse::new(stream).keep_alive(KeepAlive::default())
}
