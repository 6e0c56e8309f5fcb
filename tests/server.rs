//! HTTP API tests through `tower::ServiceExt::oneshot` (no sockets), the OpenAPI ↔ route
//! table check, and (in `server/daemon.rs`) the daemon over a real socket.
#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers of tests: a failure is a test failure

mod connections;
mod daemon;
mod hardening;
mod picks;
mod reasoning;

use std::collections::BTreeSet;
use std::sync::Arc;

use axum::body::{to_bytes, Body};
use axum::http::{header, Method, Request, StatusCode};
use axum::Router;
use futures_util::StreamExt;
use glint::camera::Frame;
use glint::results::{ObjectPose, PoseResults, PoseSource};
use glint::server::{
    app, AppState, FrameCapture, HttpSettings, LiveView, MemoryRepository, PickPage, RepoError,
    ScenePage, SceneRepository, SceneSummary, OPENAPI_JSON, ROUTES,
};
use glint::store::{GraspResult, NewScene, Pick, PickFeedback, SceneId, StoreError};
use serde_json::Value;
use tower::ServiceExt;

pub const TOKEN: &str = "b7e1c9a04f3d8e2b6a5c1f0d9e8b7a6c";
const BODY_LIMIT: usize = 1024;

pub fn frame(w: u32, h: u32) -> Frame {
    Frame::test_pattern(w, h)
}

pub struct Fixture {
    pub app: Router,
    pub state: AppState,
    pub repo: Arc<MemoryRepository>,
    pub live: Arc<LiveView>,
}

pub fn settings() -> HttpSettings {
    HttpSettings {
        auth_token: TOKEN.into(),
        body_limit_bytes: BODY_LIMIT,
        request_timeout: std::time::Duration::from_secs(10),
        event_buffer: 16,
    }
}

/// An app over a memory repository whose capture path stores the live view's latest frame.
pub fn fixture() -> Fixture {
    let repo = Arc::new(MemoryRepository::new());
    let live = Arc::new(LiveView::new());
    let slot = live.clone();
    let capture =
        FrameCapture::new(move || slot.latest().map(|f| (*f).clone()), repo.clone() as Arc<_>);
    let state = AppState::new(settings(), repo.clone(), Arc::new(capture), live.clone());
    Fixture { app: app(state.clone()), state, repo, live }
}

fn with_frame() -> Fixture {
    let f = fixture();
    f.live.publish(frame(32, 24), std::time::Instant::now());
    f
}

pub struct Reply {
    pub status: StatusCode,
    pub content_type: String,
    pub body: Vec<u8>,
}

impl Reply {
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&self.body)))
    }

    /// Asserts a JSON error with `code` and returns its message.
    pub fn error(&self, status: StatusCode, code: &str) -> String {
        assert_eq!(self.status, status, "{}", String::from_utf8_lossy(&self.body));
        assert!(self.content_type.starts_with("application/json"), "{}", self.content_type);
        let v = self.json();
        assert_eq!(v["error"]["code"], code, "{v}");
        v["error"]["message"].as_str().unwrap().to_string()
    }
}

pub async fn send(app: &Router, req: Request<Body>) -> Reply {
    let resp = app.clone().oneshot(req).await.unwrap();
    let status = resp.status();
    let content_type = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    let body = to_bytes(resp.into_body(), usize::MAX).await.unwrap().to_vec();
    Reply { status, content_type, body }
}

pub async fn get(app: &Router, uri: &str) -> Reply {
    send(app, Request::get(uri).body(Body::empty()).unwrap()).await
}

pub fn authed(method: Method, uri: &str, token: Option<&str>, body: Body) -> Request<Body> {
    let mut b = Request::builder().method(method).uri(uri);
    if let Some(t) = token {
        b = b.header(header::AUTHORIZATION, format!("Bearer {t}"));
    }
    b.body(body).unwrap()
}

/// Captures through the API; the new scene's id as the JSON carries it.
pub async fn capture(f: &Fixture) -> u64 {
    let r = send(&f.app, authed(Method::POST, "/api/v1/capture", Some(TOKEN), Body::empty())).await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", String::from_utf8_lossy(&r.body));
    r.json()["id"].as_u64().unwrap()
}

fn pose(obj_id: u32, score: f64) -> ObjectPose {
    let cam_t_obj = nalgebra::Isometry3::translation(0.0, 0.0, 0.6);
    ObjectPose::new(obj_id, &cam_t_obj, score, PoseSource::External)
}

/// The next chunk of an event stream as text (at most 5 s away).
pub async fn next_chunk(stream: &mut axum::body::BodyDataStream) -> String {
    let chunk = tokio::time::timeout(std::time::Duration::from_secs(5), stream.next()).await;
    String::from_utf8(chunk.unwrap().unwrap().unwrap().to_vec()).unwrap()
}

/// Opens `GET /api/v1/events` and returns its body stream.
pub async fn open_events(app: &Router) -> axum::body::BodyDataStream {
    let resp =
        app.clone().oneshot(Request::get("/api/v1/events").body(Body::empty()).unwrap()).await;
    let resp = resp.unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    assert_eq!(resp.headers()[header::CONTENT_TYPE], "text/event-stream");
    resp.into_body().into_data_stream()
}

#[tokio::test]
async fn health_and_status() {
    let f = with_frame();
    let r = get(&f.app, "/api/v1/health").await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.json()["status"], "ok");
    capture(&f).await;
    let s = get(&f.app, "/api/v1/status").await.json();
    assert_eq!(s["camera"]["state"]["state"], "idle");
    assert_eq!(s["camera"]["has_frame"], true);
    assert_eq!(s["camera"]["frames_total"], 1);
    assert_eq!(s["store"]["scenes"], 1);
    assert_eq!(s["store"]["bytes"], 32 * 24 * 3 + 32 * 24 * 4);
}

#[tokio::test]
async fn capture_stores_the_latest_frame_and_broadcasts() {
    let f = with_frame();
    let mut events = f.state.subscribe();
    let body = Body::from(r#"{"note": "bin 3"}"#);
    let r = send(&f.app, authed(Method::POST, "/api/v1/capture", Some(TOKEN), body)).await;
    assert_eq!(r.status, StatusCode::CREATED);
    let scene = r.json();
    assert_eq!(scene["note"], "bin 3");
    assert_eq!((scene["width"].as_u64(), scene["height"].as_u64()), (Some(32), Some(24)));
    let id = scene["id"].as_u64().unwrap();
    assert_eq!(f.repo.frame(SceneId(id)).unwrap().unwrap().rgb, frame(32, 24).rgb);
    let ev = events.try_recv().unwrap();
    assert_eq!(serde_json::to_value(&ev).unwrap()["scene"]["id"], id);
}

#[tokio::test]
async fn capture_without_frame_is_503() {
    let f = fixture();
    let r = send(&f.app, authed(Method::POST, "/api/v1/capture", Some(TOKEN), Body::empty())).await;
    r.error(StatusCode::SERVICE_UNAVAILABLE, "no_frame");
    get(&f.app, "/api/v1/live/rgb.png").await.error(StatusCode::SERVICE_UNAVAILABLE, "no_frame");
}

#[tokio::test]
async fn mutating_routes_need_the_token() {
    let f = with_frame();
    let id = capture(&f).await;
    let del = format!("/api/v1/scenes/{id}");
    for token in [None, Some("wrong"), Some(&TOKEN[..TOKEN.len() - 1]), Some("")] {
        for (m, uri) in [(Method::POST, "/api/v1/capture"), (Method::DELETE, del.as_str())] {
            let r = send(&f.app, authed(m.clone(), uri, token, Body::empty())).await;
            r.error(StatusCode::UNAUTHORIZED, "unauthorized");
        }
    }
    // A non-bearer scheme with the right secret is refused too.
    let req = Request::post("/api/v1/capture")
        .header(header::AUTHORIZATION, format!("Basic {TOKEN}"))
        .body(Body::empty())
        .unwrap();
    send(&f.app, req).await.error(StatusCode::UNAUTHORIZED, "unauthorized");
    // Nothing was created or deleted.
    assert_eq!(f.repo.list(0, 10).unwrap().total, 1);
    let r = send(&f.app, authed(Method::DELETE, &del, Some(TOKEN), Body::empty())).await;
    assert_eq!(r.status, StatusCode::NO_CONTENT);
    get(&f.app, &del).await.error(StatusCode::NOT_FOUND, "not_found");
    let r = send(&f.app, authed(Method::DELETE, &del, Some(TOKEN), Body::empty())).await;
    r.error(StatusCode::NOT_FOUND, "not_found");
}

#[tokio::test]
async fn oversized_body_is_413() {
    let f = with_frame();
    let note = "x".repeat(BODY_LIMIT + 1);
    let body = Body::from(format!(r#"{{"note": "{note}"}}"#));
    let r = send(&f.app, authed(Method::POST, "/api/v1/capture", Some(TOKEN), body)).await;
    r.error(StatusCode::PAYLOAD_TOO_LARGE, "payload_too_large");
    assert_eq!(f.repo.list(0, 10).unwrap().total, 0);
}

#[tokio::test]
async fn malformed_input_is_400_json() {
    let f = with_frame();
    for body in ["{", r#"{"note": 5}"#, r#"{"unknown": 1}"#, "null", r#""x""#] {
        let r =
            send(&f.app, authed(Method::POST, "/api/v1/capture", Some(TOKEN), body.into())).await;
        r.error(StatusCode::BAD_REQUEST, "bad_request");
    }
    for uri in [
        "/api/v1/scenes/abc",
        "/api/v1/scenes/-1",
        "/api/v1/scenes/1/rgb.png?max_width=x",
        "/api/v1/scenes/1/rgb.png?max_width=2",
        "/api/v1/scenes?limit=0",
        "/api/v1/scenes?limit=100000",
        "/api/v1/scenes?offset=-3",
        "/api/v1/scenes?bogus=1",
    ] {
        get(&f.app, uri).await.error(StatusCode::BAD_REQUEST, "bad_request");
    }
}

#[tokio::test]
async fn unknown_scene_and_route_are_404_json() {
    let f = with_frame();
    for uri in [
        "/api/v1/scenes/99",
        "/api/v1/scenes/99/rgb.png",
        "/api/v1/scenes/99/depth.png",
        "/api/v1/scenes/99/bop",
        "/api/v1/scenes/99/poses",
    ] {
        let msg = get(&f.app, uri).await.error(StatusCode::NOT_FOUND, "not_found");
        assert_eq!(msg, "scene 99 not found");
    }
    get(&f.app, "/api/v2/nope").await.error(StatusCode::NOT_FOUND, "route_not_found");
    let r = send(&f.app, authed(Method::PUT, "/api/v1/health", None, Body::empty())).await;
    r.error(StatusCode::METHOD_NOT_ALLOWED, "method_not_allowed");
}

#[tokio::test]
async fn scenes_are_listed_newest_first_with_pages() {
    let f = with_frame();
    let mut ids = Vec::new();
    for _ in 0..5 {
        ids.push(capture(&f).await);
    }
    let page = get(&f.app, "/api/v1/scenes?offset=1&limit=2").await.json();
    assert_eq!(page["total"], 5);
    assert_eq!((page["offset"].as_u64(), page["limit"].as_u64()), (Some(1), Some(2)));
    let got: Vec<u64> =
        page["scenes"].as_array().unwrap().iter().map(|s| s["id"].as_u64().unwrap()).collect();
    assert_eq!(got, [ids[3], ids[2]]);
    let all = get(&f.app, "/api/v1/scenes").await.json();
    assert_eq!(all["scenes"].as_array().unwrap().len(), 5);
    let one = get(&f.app, &format!("/api/v1/scenes/{}", ids[0])).await.json();
    assert_eq!(one["id"], ids[0]);
}

#[tokio::test]
async fn scene_and_live_images_are_pngs() {
    let f = with_frame();
    let id = capture(&f).await;
    for uri in [
        format!("/api/v1/scenes/{id}/rgb.png"),
        format!("/api/v1/scenes/{id}/depth.png"),
        "/api/v1/live/rgb.png".to_string(),
        "/api/v1/live/depth.png".to_string(),
    ] {
        let r = get(&f.app, &uri).await;
        assert_eq!(r.status, StatusCode::OK, "{uri}");
        assert_eq!(r.content_type, "image/png");
        let img = image::load_from_memory(&r.body).unwrap();
        assert_eq!((img.width(), img.height()), (32, 24), "{uri}");
        let thumb = get(&f.app, &format!("{uri}?max_width=16")).await;
        let img = image::load_from_memory(&thumb.body).unwrap();
        assert_eq!((img.width(), img.height()), (16, 12), "{uri}");
    }
    let rgb = get(&f.app, &format!("/api/v1/scenes/{id}/rgb.png")).await;
    assert_eq!(image::load_from_memory(&rgb.body).unwrap().to_rgb8().into_raw(), frame(32, 24).rgb);
}

#[tokio::test]
async fn bop_export_is_a_tar_with_bop_files() {
    let f = with_frame();
    let id = capture(&f).await;
    let r = get(&f.app, &format!("/api/v1/scenes/{id}/bop")).await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.content_type, "application/x-tar");
    assert_eq!(&r.body[257..263], b"ustar\0");
    assert_eq!(r.body.len() % 512, 0);
    let text = String::from_utf8_lossy(&r.body);
    for name in ["scene_camera.json", "rgb/000000.png", "depth/000000.png"] {
        assert!(text.contains(name), "{name}");
    }
    assert!(!text.contains("scene_pose_est.json"));
    // Pseudo-labels ride along even without results: an empty scene_gt.json and the sidecar.
    for name in ["scene_gt.json", "scene_pseudo_labels.json", "glint.pseudo_labels/1"] {
        assert!(text.contains(name), "{name}");
    }

    // With results and a pick whose grasp failed: that pose is withheld, the other a label.
    let results = PoseResults::new(vec![pose(1, 0.9), pose(2, 0.8)]);
    assert!(f.repo.set_pose_results(SceneId(id), results).unwrap());
    assert!(f.repo.add_pick(Pick::feedback(SceneId(id), 1, true, 5)).unwrap());
    let failure = PickFeedback { result: GraspResult::Failure, time_unix_ms: 6 };
    assert!(f.repo.set_pick_feedback(SceneId(id), 0, failure).unwrap().is_some());
    let r = get(&f.app, &format!("/api/v1/scenes/{id}/bop")).await;
    let text = String::from_utf8_lossy(&r.body);
    assert!(text.contains("scene_pose_est.json"));
    assert!(text.contains(r#""withheld": "failed_grasp""#), "{text}");
    assert!(text.contains(r#""result": "failure""#), "{text}");
}

#[tokio::test]
async fn pose_seam_answers_409_until_results_exist() {
    let f = with_frame();
    get(&f.app, "/api/v1/next-pick").await.error(StatusCode::NOT_FOUND, "not_found");
    let id = capture(&f).await;
    let msg = get(&f.app, &format!("/api/v1/scenes/{id}/poses"))
        .await
        .error(StatusCode::CONFLICT, "no_pose_results");
    assert!(msg.starts_with("no pose results for this scene yet"), "{msg}");
    get(&f.app, "/api/v1/next-pick").await.error(StatusCode::CONFLICT, "no_pose_results");

    let results = PoseResults::new(vec![pose(1, 0.4), pose(2, 0.9), pose(3, f64::NAN)]);
    assert!(f.repo.set_pose_results(SceneId(id), results).unwrap());
    assert!(!f.repo.set_pose_results(SceneId(999), PoseResults::new(Vec::new())).unwrap());
    let p = get(&f.app, &format!("/api/v1/scenes/{id}/poses")).await;
    assert_eq!(p.status, StatusCode::OK);
    assert_eq!(p.json()["objects"].as_array().unwrap().len(), 3);
    assert_eq!(p.json()["schema_version"], glint::results::POSE_RESULTS_SCHEMA);
    let one = get(&f.app, &format!("/api/v1/scenes/{id}/poses/1")).await.json();
    assert_eq!(
        (one["pose"]["obj_id"].as_u64(), one["pose"]["source"].as_str()),
        (Some(2), Some("external"))
    );
    let msg = get(&f.app, &format!("/api/v1/scenes/{id}/poses/3"))
        .await
        .error(StatusCode::NOT_FOUND, "not_found");
    assert_eq!(msg, format!("pose 3 of scene {id} not found"));
    // Per pose, the policy's verdict: 1 is pickable but outranked, 2 is the pick, 3 has no
    // finite score.
    assert_eq!(p.json()["not_picked_because"], serde_json::json!(["outranked", null, "low_score"]));
    let pick = get(&f.app, "/api/v1/next-pick").await.json();
    assert_eq!((pick["scene_id"].as_u64(), pick["obj_id"].as_u64()), (Some(id), Some(2)));
    assert_eq!((pick["frame"].as_str(), pick["instance"].as_u64()), (Some("base"), Some(1)));
    // Identity hand-eye by default: the base pose is the camera pose.
    assert_eq!(pick["base_t_obj"]["t_m"], serde_json::json!([0.0, 0.0, 0.6]));
    // A newer scene without results blocks next-pick again: no stale picks.
    capture(&f).await;
    get(&f.app, "/api/v1/next-pick").await.error(StatusCode::CONFLICT, "no_pose_results");
}

/// Issue 15 item 6: the overlays answer 404 for an unknown scene, 409 `no_pose_results`
/// before results exist, then a PNG of the colour image's size (no reasoner here, so no
/// meshes: no contour, only the next pick's grasp axis).
#[tokio::test]
async fn pose_overlays_follow_the_pose_seam() {
    let f = with_frame();
    get(&f.app, "/api/v1/scenes/999/overlay.png").await.error(StatusCode::NOT_FOUND, "not_found");
    get(&f.app, "/api/v1/live/overlay.png").await.error(StatusCode::NOT_FOUND, "not_found");
    let id = capture(&f).await;
    let scene = format!("/api/v1/scenes/{id}/overlay.png");
    get(&f.app, &scene).await.error(StatusCode::CONFLICT, "no_pose_results");
    get(&f.app, "/api/v1/live/overlay.png").await.error(StatusCode::CONFLICT, "no_pose_results");
    let results = PoseResults::new(vec![pose(1, 0.9)]);
    assert!(f.repo.set_pose_results(SceneId(id), results).unwrap());
    let plain = get(&f.app, &format!("/api/v1/scenes/{id}/rgb.png")).await;
    // A newer scene without results: the live overlay still shows the posed one.
    capture(&f).await;
    for uri in [scene.as_str(), "/api/v1/live/overlay.png"] {
        let r = get(&f.app, uri).await;
        assert_eq!((r.status, r.content_type.as_str()), (StatusCode::OK, "image/png"), "{uri}");
        let img = image::load_from_memory(&r.body).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (32, 24), "{uri}");
        if uri == scene {
            // Without meshes no contour: only the next pick's grasp axis is drawn.
            let plain = image::load_from_memory(&plain.body).unwrap().to_rgb8();
            let changed: Vec<_> = img
                .pixels()
                .zip(plain.pixels())
                .filter(|(a, b)| a != b)
                .map(|(a, _)| a.0)
                .collect();
            assert!(!changed.is_empty(), "no grasp axis");
            assert!(changed.iter().all(|c| *c == glint::render::overlay::GRASP_AXIS_RGB));
        }
    }
}

#[tokio::test]
async fn events_stream_new_scenes() {
    let f = with_frame();
    let mut stream = open_events(&f.app).await;
    let id = capture(&f).await;
    let text = next_chunk(&mut stream).await;
    assert!(text.contains("event: scene_created"), "{text}");
    let data = text.lines().find_map(|l| l.strip_prefix("data: ")).unwrap();
    let v: Value = serde_json::from_str(data).unwrap();
    assert_eq!(v["scene"]["id"], id);
    let del = format!("/api/v1/scenes/{id}");
    let r = send(&f.app, authed(Method::DELETE, &del, Some(TOKEN), Body::empty())).await;
    assert_eq!(r.status, StatusCode::NO_CONTENT);
    let text = next_chunk(&mut stream).await;
    assert!(text.contains("event: scene_deleted"), "{text}");
    assert!(text.contains(&format!(r#""id":{id}"#)), "{text}");
    // Shutdown ends the stream so graceful shutdown can finish.
    f.state.begin_shutdown();
    let end = tokio::time::timeout(std::time::Duration::from_secs(5), stream.next()).await.unwrap();
    assert!(end.is_none());
}

#[tokio::test]
async fn metrics_count_requests_and_camera() {
    let f = with_frame();
    get(&f.app, "/api/v1/health").await;
    get(&f.app, "/api/v1/scenes/77").await;
    let r = get(&f.app, "/metrics").await;
    assert_eq!(r.status, StatusCode::OK);
    assert!(r.content_type.starts_with("text/plain; version=0.0.4"));
    let text = String::from_utf8(r.body).unwrap();
    assert!(
        text.contains(
            r#"glint_http_requests_total{method="GET",route="/api/v1/health",status="200"} 1"#
        ),
        "{text}"
    );
    assert!(
        text.contains(
            r#"glint_http_requests_total{method="GET",route="/api/v1/scenes/{id}",status="404"} 1"#
        ),
        "{text}"
    );
    assert!(text.contains("glint_camera_frames_total 1"));
    assert!(text.contains("glint_store_bytes 0"));
    assert!(text.contains(
        r#"glint_http_request_duration_seconds_count{method="GET",route="/api/v1/health"} 1"#
    ));
}

#[tokio::test]
async fn dashboard_is_served() {
    let f = fixture();
    let r = get(&f.app, "/").await;
    assert_eq!(r.status, StatusCode::OK);
    assert!(r.content_type.starts_with("text/html"));
    let html = String::from_utf8(r.body).unwrap();
    assert!(html.contains("app.js") && html.contains("style.css"));
    for (uri, ct) in [
        ("/app.js", "text/javascript"),
        ("/style.css", "text/css"),
        ("/openapi.json", "application/json"),
    ] {
        let r = get(&f.app, uri).await;
        assert_eq!(r.status, StatusCode::OK);
        assert!(r.content_type.starts_with(ct), "{uri}: {}", r.content_type);
        assert!(!r.body.is_empty());
    }
    // The script only calls routes that exist.
    let js = String::from_utf8(get(&f.app, "/app.js").await.body).unwrap();
    assert!(js.contains(r#"const API = "api/v1";"#));
    // Every element the script looks up exists in the page.
    let html = String::from_utf8(get(&f.app, "/").await.body).unwrap();
    let ids: Vec<&str> = js.split("$(\"").skip(1).filter_map(|s| s.split('"').next()).collect();
    assert!(ids.len() > 10, "{ids:?}");
    for id in ids {
        assert!(html.contains(&format!("id=\"{id}\"")), "web/index.html lacks id {id}");
    }
    for path in
        ["${API}/status", "${API}/scenes", "${API}/events", "${API}/capture", "${API}/live/"]
    {
        assert!(js.contains(path), "{path}");
    }
}

/// A repository whose every call fails with a detailed backend message.
struct BrokenRepo;

const SECRET: &str = "/var/lib/glint/store/conf: permission denied (os error 13)";

fn broken() -> RepoError {
    RepoError::Backend {
        context: "reading",
        source: StoreError::Corrupt { path: SECRET.into(), problem: SECRET.into() },
    }
}

impl SceneRepository for BrokenRepo {
    fn insert(&self, _: NewScene) -> Result<SceneSummary, RepoError> {
        Err(broken())
    }
    fn list(&self, _: usize, _: usize) -> Result<ScenePage, RepoError> {
        Err(broken())
    }
    fn get(&self, _: SceneId) -> Result<Option<SceneSummary>, RepoError> {
        Err(broken())
    }
    fn frame(&self, _: SceneId) -> Result<Option<Frame>, RepoError> {
        Err(broken())
    }
    fn delete(&self, _: SceneId) -> Result<bool, RepoError> {
        Err(broken())
    }
    fn pose_results(&self, _: SceneId) -> Result<Option<PoseResults>, RepoError> {
        Err(broken())
    }
    fn latest_id(&self) -> Result<Option<SceneId>, RepoError> {
        Err(broken())
    }
    fn size_bytes(&self) -> Result<u64, RepoError> {
        Err(broken())
    }
    fn set_pose_results(&self, _: SceneId, _: PoseResults) -> Result<bool, RepoError> {
        Err(broken())
    }
    fn add_pick(&self, _: Pick) -> Result<bool, RepoError> {
        Err(broken())
    }
    fn picks(&self, _: usize, _: usize) -> Result<PickPage, RepoError> {
        Err(broken())
    }
    fn scene_picks(&self, _: SceneId) -> Result<Vec<Pick>, RepoError> {
        Err(broken())
    }
    fn set_pick_feedback(
        &self,
        _: SceneId,
        _: usize,
        _: glint::store::PickFeedback,
    ) -> Result<Option<Pick>, RepoError> {
        Err(broken())
    }
}

#[tokio::test]
async fn errors_do_not_leak_internals() {
    let repo: Arc<dyn SceneRepository> = Arc::new(BrokenRepo);
    let live = Arc::new(LiveView::new());
    live.publish(frame(8, 8), std::time::Instant::now());
    let slot = live.clone();
    let capture = FrameCapture::new(move || slot.latest().map(|f| (*f).clone()), repo.clone());
    let app = app(AppState::new(settings(), repo, Arc::new(capture), live));
    let mut replies = Vec::new();
    for uri in [
        "/api/v1/status",
        "/api/v1/scenes",
        "/api/v1/scenes/1",
        "/api/v1/scenes/1/bop",
        "/api/v1/next-pick",
        "/api/v1/picks",
    ] {
        replies.push(get(&app, uri).await);
    }
    replies.push(
        send(&app, authed(Method::POST, "/api/v1/capture", Some(TOKEN), Body::empty())).await,
    );
    replies.push(
        send(&app, authed(Method::DELETE, "/api/v1/scenes/1", Some(TOKEN), Body::empty())).await,
    );
    for r in &replies {
        assert_eq!(r.error(StatusCode::INTERNAL_SERVER_ERROR, "internal"), "internal server error");
        let text = String::from_utf8_lossy(&r.body);
        assert!(!text.contains("permission") && !text.contains("/var/lib"), "{text}");
    }
    // Metrics still answer, without the store gauges.
    let m = get(&app, "/metrics").await;
    assert_eq!(m.status, StatusCode::OK);
    assert!(!String::from_utf8(m.body).unwrap().contains("glint_store_bytes"));
}

fn spec_routes() -> BTreeSet<(String, String)> {
    let spec: Value = serde_json::from_str(OPENAPI_JSON).unwrap();
    let mut out = BTreeSet::new();
    for (path, ops) in spec["paths"].as_object().unwrap() {
        for (method, op) in ops.as_object().unwrap() {
            assert!(op["responses"].is_object(), "{method} {path} has responses");
            out.insert((method.to_uppercase(), path.clone()));
        }
    }
    out
}

#[test]
fn openapi_matches_the_route_table() {
    let table: BTreeSet<(String, String)> =
        ROUTES.iter().map(|r| (r.method.to_string(), r.path.to_string())).collect();
    assert_eq!(table.len(), ROUTES.len(), "duplicate routes");
    let spec = spec_routes();
    let missing: Vec<_> = table.difference(&spec).collect();
    let extra: Vec<_> = spec.difference(&table).collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "not in spec: {missing:?}; not routed: {extra:?}"
    );
    // Authenticated routes and only those declare bearer security; summaries agree.
    let doc: Value = serde_json::from_str(OPENAPI_JSON).unwrap();
    for r in ROUTES {
        let op = &doc["paths"][r.path][r.method.to_lowercase()];
        assert_eq!(op["security"].is_array(), r.auth, "{} {}", r.method, r.path);
        assert_eq!(op["summary"], r.summary, "{} {}", r.method, r.path);
    }
}

/// Every table entry is really routed: its method+path reaches a handler (not the
/// router's 404/405 fallbacks), so the table, the router and the spec are the same set.
#[tokio::test]
async fn every_table_route_is_served() {
    let f = with_frame();
    let id = capture(&f).await;
    // DELETE last: it removes the scene the other routes read.
    let ordered = ROUTES.iter().filter(|r| r.method != "DELETE");
    for r in ordered.chain(ROUTES.iter().filter(|r| r.method == "DELETE")) {
        if r.path == "/api/v1/events" {
            continue; // An endless stream; covered by events_stream_new_scenes.
        }
        let uri = r.path.replace("{id}", &id.to_string()).replace("{index}", "0");
        let token = r.auth.then_some(TOKEN);
        let method = Method::from_bytes(r.method.as_bytes()).unwrap();
        let reply = send(&f.app, authed(method, &uri, token, Body::empty())).await;
        let code = if reply.content_type.starts_with("application/json") && !reply.body.is_empty() {
            reply.json()["error"]["code"].as_str().map(str::to_string)
        } else {
            None
        };
        // Reaching the handler is what counts: its own errors (no results yet, an empty
        // pick body, no camera wired) are fine, the router's fallbacks are not.
        assert!(
            reply.status.is_success()
                || !matches!(
                    code.as_deref(),
                    None | Some("route_not_found" | "method_not_allowed")
                ),
            "{} {uri}: {} {:?}",
            r.method,
            reply.status,
            code
        );
    }
    let _stream = open_events(&f.app).await;
}

struct SlowCapture;

impl glint::server::CaptureTrigger for SlowCapture {
    fn capture(
        &self,
        _: glint::server::CaptureRequest,
    ) -> Result<SceneSummary, glint::server::CaptureError> {
        std::thread::sleep(std::time::Duration::from_millis(500));
        Err(glint::server::CaptureError::NoFrame)
    }
}

#[tokio::test]
async fn slow_requests_time_out_with_json_408() {
    let mut s = settings();
    s.request_timeout = std::time::Duration::from_millis(50);
    let state = AppState::new(
        s,
        Arc::new(MemoryRepository::new()),
        Arc::new(SlowCapture),
        Arc::new(LiveView::new()),
    );
    let app = app(state.clone());
    let r = send(&app, authed(Method::POST, "/api/v1/capture", Some(TOKEN), Body::empty())).await;
    r.error(StatusCode::REQUEST_TIMEOUT, "timeout");
    assert_eq!(state.http_metrics().count("POST", "/api/v1/capture", 408), 1);
}
