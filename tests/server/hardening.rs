//! Issue #16 through the router (no sockets): picks one at a time and always recorded, a busy
//! camera's own status, timed-out captures and picks announced and idempotent, reads racing
//! deletes, a full disk, JSON-array bodies, the bearer scheme's case, security headers, the
//! metrics label flood. The socket-level defects are in `connections.rs`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers of tests: a failure is a test failure

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::{header, Method, Request, StatusCode};
use glint::camera::{
    Camera, CameraError, CameraIntrinsics, CameraState, DeviceInfo, Frame, PickOutcome,
    PickRefusal, PickRequest, PickSettle, PickableCamera,
};
use glint::config::{CaptureConfig, PickConfig};
use glint::server::daemon::{capture_loop, pipeline_loop, CameraCommands, FrameQueue};
use glint::server::sled_repo::SledRepository;
use glint::server::{
    app, AppState, CaptureError, CaptureRequest, CaptureTrigger, FrameCapture, HttpSettings,
    LiveView, PickWiring, SceneRepository, SceneSummary,
};
use glint::store::{Store, StoreConfig};
use serde_json::{json, Value};

use super::daemon::FakeCamera;
use super::{authed, frame, get, send, settings, Reply, TOKEN};

/// A camera that acts picks out slowly and counts them: the ground truth of what the camera
/// did, to hold the recorded picks against.
struct CountingCamera {
    inner: FakeCamera,
    instances: usize,
    acted: Arc<AtomicUsize>,
    act_time: Duration,
}

impl Camera for CountingCamera {
    fn open(&mut self) -> Result<(), CameraError> {
        self.inner.open()
    }
    fn start(&mut self) -> Result<(), CameraError> {
        self.inner.start()
    }
    fn next_frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError> {
        self.inner.next_frame(timeout)
    }
    fn stop(&mut self) -> Result<(), CameraError> {
        self.inner.stop()
    }
    fn state(&self) -> CameraState {
        self.inner.state()
    }
    fn device_info(&self) -> Result<&DeviceInfo, CameraError> {
        self.inner.device_info()
    }
    fn intrinsics(&self) -> Result<&CameraIntrinsics, CameraError> {
        self.inner.intrinsics()
    }
    fn depth_scale(&self) -> Result<f32, CameraError> {
        self.inner.depth_scale()
    }
    fn as_pickable(&mut self) -> Option<&mut dyn PickableCamera> {
        Some(self)
    }
}

impl PickableCamera for CountingCamera {
    fn pick(&mut self, _: &PickRequest) -> Result<PickOutcome, CameraError> {
        if self.instances == 0 {
            return Err(CameraError::PickRefused(PickRefusal::EmptyTote));
        }
        std::thread::sleep(self.act_time);
        let before = self.instances;
        self.instances -= 1;
        self.acted.fetch_add(1, Ordering::SeqCst);
        Ok(PickOutcome {
            removed_index: 0,
            removed_cam_t_obj_m: [0.0, 0.0, 0.6],
            match_distance_m: 0.0,
            instances_before: before,
            instances_after: self.instances,
            settle: PickSettle {
                steps: 1,
                at_rest: true,
                max_displacement_m: 0.0,
                max_mesh_penetration_m: 0.0,
                elapsed_s: self.act_time.as_secs_f64(),
            },
            refilled: false,
        })
    }
}

/// The router with a camera thread, as in the daemon, over `repo`.
struct Rig {
    app: axum::Router,
    state: AppState,
    repo: Arc<dyn SceneRepository>,
    acted: Arc<AtomicUsize>,
    stop: Arc<AtomicBool>,
    queue: Arc<FrameQueue>,
    threads: Vec<JoinHandle<()>>,
}

impl Drop for Rig {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.queue.close();
        for t in self.threads.drain(..) {
            t.join().unwrap();
        }
    }
}

/// Pick wait of the rigs (the camera thread must take a pick within it).
const PICK_WAIT: Duration = Duration::from_millis(400);

fn rig(repo: Arc<dyn SceneRepository>, settings: HttpSettings, act_time: Duration) -> Rig {
    let live = Arc::new(LiveView::new());
    let slot = live.clone();
    let trigger = FrameCapture::new(move || slot.latest().map(|f| (*f).clone()), repo.clone());
    let state = AppState::new(settings, repo.clone(), Arc::new(trigger), live.clone());
    let acted = Arc::new(AtomicUsize::new(0));
    let camera = CountingCamera {
        inner: FakeCamera::new(Duration::from_millis(5), 0),
        instances: 9,
        acted: acted.clone(),
        act_time,
    };
    let (commands, rx) = CameraCommands::channel(PICK_WAIT);
    let config = PickConfig { frame_timeout: PICK_WAIT, ..PickConfig::default() };
    assert!(state.set_picks(PickWiring { config, camera: Arc::new(commands) }));
    let stop = Arc::new(AtomicBool::new(false));
    let queue = Arc::new(FrameQueue::new(2));
    let cfg = CaptureConfig {
        frame_timeout: Duration::from_millis(50),
        frame_queue: 2,
        camera_retry: Duration::from_millis(20),
        sim_layout: Default::default(),
    };
    let camera_thread = {
        let (queue, live, stop) = (queue.clone(), live.clone(), stop.clone());
        std::thread::spawn(move || {
            capture_loop(Box::new(camera), &rx, &queue, &live, &stop, &cfg, PICK_WAIT);
        })
    };
    let pipeline_thread = {
        let (queue, live, stop) = (queue.clone(), live.clone(), stop.clone());
        std::thread::spawn(move || pipeline_loop(&queue, &live, &stop))
    };
    let deadline = Instant::now() + Duration::from_secs(60);
    while live.latest().is_none() {
        assert!(Instant::now() < deadline, "no frame");
        std::thread::sleep(Duration::from_millis(10));
    }
    let app = app(state.clone());
    Rig { app, state, repo, acted, stop, queue, threads: vec![camera_thread, pipeline_thread] }
}

async fn post(app: &axum::Router, uri: &str, body: Value, key: Option<&str>) -> Reply {
    let mut req = authed(Method::POST, uri, Some(TOKEN), Body::from(body.to_string()));
    if let Some(k) = key {
        req.headers_mut().insert("idempotency-key", k.parse().unwrap());
    }
    send(app, req).await
}

async fn capture_id(app: &axum::Router) -> u64 {
    let r = post(app, "/api/v1/capture", json!({}), None).await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", String::from_utf8_lossy(&r.body));
    r.json()["id"].as_u64().unwrap()
}

fn pick_count(repo: &dyn SceneRepository) -> usize {
    repo.picks(0, 1000).unwrap().total
}

/// Issue #16 items 1 and 2: of concurrent picks, the camera acts out exactly the ones answered
/// 201, and every one of them is recorded; the others are refused up front with 429
/// `camera_busy` and `Retry-After`, never a 500 or a 503 `no_frame` after the fact. The act
/// takes longer than the wait for the camera to take a pick.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_picks_are_refused_up_front_and_every_acted_pick_is_recorded() {
    let r = rig(Arc::new(glint::server::MemoryRepository::new()), settings(), PICK_WAIT * 2);
    let scene = capture_id(&r.app).await;
    for round in 0..2 {
        let picks = (0..8).map(|_| {
            let app = r.app.clone();
            tokio::spawn(async move {
                post(&app, "/api/v1/picks", json!({"scene_id": scene, "sim_instance": 0}), None)
                    .await
            })
        });
        let replies: Vec<Reply> =
            futures_util::future::join_all(picks).await.into_iter().map(Result::unwrap).collect();
        let created = replies.iter().filter(|x| x.status == StatusCode::CREATED).count();
        for x in replies.iter().filter(|x| x.status != StatusCode::CREATED) {
            let msg = x.error(StatusCode::TOO_MANY_REQUESTS, "camera_busy");
            assert!(msg.contains("one at a time"), "{msg}");
        }
        assert!(created >= 1, "round {round}");
        assert_eq!(r.acted.load(Ordering::SeqCst), pick_count(r.repo.as_ref()), "round {round}");
    }
    // The pick's own reply says what the camera did.
    let one =
        post(&r.app, "/api/v1/picks", json!({"scene_id": scene, "sim_instance": 0}), None).await;
    assert_eq!(one.status, StatusCode::CREATED, "{}", String::from_utf8_lossy(&one.body));
    let o = &one.json()["pick"]["outcome"];
    assert_eq!(
        o["instances_before"].as_u64().unwrap(),
        9 - (r.acted.load(Ordering::SeqCst) as u64 - 1)
    );
    assert_eq!(r.acted.load(Ordering::SeqCst), pick_count(r.repo.as_ref()));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_busy_pick_carries_retry_after() {
    let r = rig(Arc::new(glint::server::MemoryRepository::new()), settings(), PICK_WAIT);
    let scene = capture_id(&r.app).await;
    let app = r.app.clone();
    let first = tokio::spawn(async move {
        post(&app, "/api/v1/picks", json!({"scene_id": scene, "sim_instance": 0}), None).await
    });
    tokio::time::sleep(Duration::from_millis(100)).await;
    let req = authed(
        Method::POST,
        "/api/v1/picks",
        Some(TOKEN),
        Body::from(json!({"scene_id": scene, "sim_instance": 0}).to_string()),
    );
    let resp = tower::ServiceExt::oneshot(r.app.clone(), req).await.unwrap();
    assert_eq!(resp.status(), StatusCode::TOO_MANY_REQUESTS);
    assert_eq!(resp.headers()[header::RETRY_AFTER], "1");
    assert_eq!(first.await.unwrap().status, StatusCode::CREATED);
}

/// Issue #16 items 1 and 7: a pick whose request times out is acted out, recorded, announced,
/// and a retry with the same `Idempotency-Key` returns it instead of picking again.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_timed_out_pick_is_recorded_announced_and_replayed() {
    let mut s = settings();
    s.request_timeout = Duration::from_millis(150);
    let r = rig(Arc::new(glint::server::MemoryRepository::new()), s, Duration::from_millis(600));
    let scene = capture_id(&r.app).await;
    let mut events = r.state.subscribe();
    let body = json!({"scene_id": scene, "sim_instance": 0});
    let timed_out = post(&r.app, "/api/v1/picks", body.clone(), Some("pick-1")).await;
    let msg = timed_out.error(StatusCode::REQUEST_TIMEOUT, "timeout");
    assert!(msg.contains("Idempotency-Key"), "{msg}");
    // The pick goes on without its request: announced, recorded.
    let deadline = Instant::now() + Duration::from_secs(10);
    let picked = loop {
        match events.try_recv() {
            Ok(e) => {
                let v = serde_json::to_value(&e).unwrap();
                if v["kind"] == "picked" {
                    break v;
                }
            }
            Err(_) => {
                assert!(Instant::now() < deadline, "no pick event");
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    };
    assert_eq!(pick_count(r.repo.as_ref()), 1);
    assert_eq!(r.acted.load(Ordering::SeqCst), 1);
    // The retry (a longer timeout now would not matter: the result is kept) replays it.
    let again = post(&r.app, "/api/v1/picks", body.clone(), Some("pick-1")).await;
    assert_eq!(again.status, StatusCode::CREATED, "{}", String::from_utf8_lossy(&again.body));
    assert_eq!(again.json()["pick"], picked["pick"]);
    assert_eq!(r.acted.load(Ordering::SeqCst), 1, "a retry did not pick again");
    // The same key with another body is refused.
    let other = json!({"scene_id": scene, "sim_instance": 1});
    post(&r.app, "/api/v1/picks", other, Some("pick-1"))
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY, "idempotency_key_reused");
}

/// A capture that stores slowly (a slow disk).
struct SlowStore {
    inner: FrameCapture<Box<dyn Fn() -> Option<Frame> + Send + Sync>>,
    delay: Duration,
}

impl CaptureTrigger for SlowStore {
    fn capture(&self, request: CaptureRequest) -> Result<SceneSummary, CaptureError> {
        std::thread::sleep(self.delay);
        self.inner.capture(request)
    }
}

/// Issue #16 item 7: a capture whose request times out is stored once, announced, and the
/// retry with the same key gets that scene (no duplicate).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_timed_out_capture_is_announced_and_replayed_not_duplicated() {
    let repo = Arc::new(glint::server::MemoryRepository::new());
    let source: Box<dyn Fn() -> Option<Frame> + Send + Sync> = Box::new(|| Some(frame(8, 6)));
    let trigger = SlowStore {
        inner: FrameCapture::new(source, repo.clone() as Arc<dyn SceneRepository>),
        delay: Duration::from_millis(400),
    };
    let mut s = settings();
    s.request_timeout = Duration::from_millis(100);
    let state = AppState::new(s, repo.clone(), Arc::new(trigger), Arc::new(LiveView::new()));
    let app = app(state.clone());
    let mut events = state.subscribe();
    let r = post(&app, "/api/v1/capture", json!({"note": "n"}), Some("cap-1")).await;
    r.error(StatusCode::REQUEST_TIMEOUT, "timeout");
    let ev = tokio::time::timeout(Duration::from_secs(10), events.recv()).await.unwrap().unwrap();
    let id = serde_json::to_value(&ev).unwrap()["scene"]["id"].as_u64().unwrap();
    let again = post(&app, "/api/v1/capture", json!({"note": "n"}), Some("cap-1")).await;
    assert_eq!(again.status, StatusCode::CREATED);
    assert_eq!(again.json()["id"], id);
    assert_eq!(repo.list(0, 10).unwrap().total, 1, "the retry did not store a second scene");
}

fn sled_repo(dir: &std::path::Path, config: StoreConfig) -> (Store, Arc<dyn SceneRepository>) {
    let store = Store::open(dir, &config).unwrap();
    (store.clone(), Arc::new(SledRepository::new(store)))
}

/// Issue #16 item 8: reads of scenes being deleted are 404, never 500.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn reads_racing_deletes_are_404_never_500() {
    let dir = tempfile::tempdir().unwrap();
    let (store, repo) = sled_repo(dir.path(), StoreConfig::default());
    let mut ids = Vec::new();
    for k in 0..24 {
        ids.push(
            store
                .commit_scene(glint::store::synthetic::synthetic_scene(k, &Default::default()))
                .unwrap()
                .0,
        );
    }
    let live = Arc::new(LiveView::new());
    let trigger = FrameCapture::new(|| None, repo.clone());
    let app = app(AppState::new(settings(), repo, Arc::new(trigger), live));
    let reads = {
        let (app, ids) = (app.clone(), ids.clone());
        tokio::spawn(async move {
            let mut statuses = Vec::new();
            for round in 0..6 {
                for &id in &ids {
                    for uri in [
                        format!("/api/v1/scenes/{id}/rgb.png"),
                        format!("/api/v1/scenes/{id}/bop"),
                        format!("/api/v1/scenes/{id}/depth.png"),
                        "/api/v1/scenes?limit=500".to_string(),
                    ] {
                        statuses.push((uri.clone(), round, get(&app, &uri).await.status));
                    }
                }
            }
            statuses
        })
    };
    for &id in &ids {
        let r = send(
            &app,
            authed(Method::DELETE, &format!("/api/v1/scenes/{id}"), Some(TOKEN), Body::empty()),
        )
        .await;
        assert_eq!(r.status, StatusCode::NO_CONTENT);
        tokio::task::yield_now().await;
    }
    let statuses = reads.await.unwrap();
    let bad: Vec<_> = statuses
        .iter()
        .filter(|(_, _, s)| !matches!(*s, StatusCode::OK | StatusCode::NOT_FOUND))
        .collect();
    assert!(bad.is_empty(), "{bad:?}");
    assert!(statuses.iter().any(|(_, _, s)| *s == StatusCode::NOT_FOUND));
}

/// Issue #16 item 6: with the disk reserve reached, capture is 507 with its code, a pick is
/// refused before the camera acts, and reads and deletes keep working.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_full_disk_refuses_new_scenes_with_507_and_keeps_reads_and_deletes() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = StoreConfig { min_free_bytes: 1 << 30, ..StoreConfig::default() };
    let (store, repo) = sled_repo(dir.path(), cfg);
    let r = rig(repo, settings(), Duration::from_millis(10));
    let id = capture_id(&r.app).await;
    store.simulate_available_bytes(Some(4096));
    let full = post(&r.app, "/api/v1/capture", json!({}), None).await;
    let msg = full.error(StatusCode::INSUFFICIENT_STORAGE, "insufficient_storage");
    assert!(msg.contains("DELETE"), "{msg}");
    let pick =
        post(&r.app, "/api/v1/picks", json!({"scene_id": id, "sim_instance": 0}), None).await;
    pick.error(StatusCode::INSUFFICIENT_STORAGE, "insufficient_storage");
    assert_eq!(
        r.acted.load(Ordering::SeqCst),
        0,
        "the camera acted out a pick it could not record"
    );
    assert_eq!(get(&r.app, &format!("/api/v1/scenes/{id}/rgb.png")).await.status, StatusCode::OK);
    assert_eq!(get(&r.app, "/api/v1/status").await.status, StatusCode::OK);
    let del = send(
        &r.app,
        authed(Method::DELETE, &format!("/api/v1/scenes/{id}"), Some(TOKEN), Body::empty()),
    )
    .await;
    assert_eq!(del.status, StatusCode::NO_CONTENT);
    store.simulate_available_bytes(None);
    capture_id(&r.app).await;
}

/// Issue #16 item 11: a JSON array is not an object; the camera is not touched.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn json_arrays_are_refused_where_objects_are_expected() {
    let r = rig(Arc::new(glint::server::MemoryRepository::new()), settings(), Duration::ZERO);
    let scene = capture_id(&r.app).await;
    for (uri, body) in [
        ("/api/v1/picks", json!([scene, true, null, null, "base", 0])),
        ("/api/v1/picks", json!([])),
        ("/api/v1/capture", json!([])),
        ("/api/v1/capture", json!(["note"])),
    ] {
        let msg = post(&r.app, uri, body, None).await.error(StatusCode::BAD_REQUEST, "bad_request");
        assert!(msg.contains("must be a JSON object"), "{msg}");
    }
    assert_eq!(r.acted.load(Ordering::SeqCst), 0);
    assert_eq!(r.repo.list(0, 10).unwrap().total, 1);
}

/// Issue #16 item 11: the bearer scheme is case-insensitive.
#[tokio::test]
async fn the_bearer_scheme_is_case_insensitive() {
    let f = super::fixture();
    f.live.publish(frame(8, 6), Instant::now());
    for scheme in ["bearer", "BEARER", "Bearer"] {
        let req = Request::post("/api/v1/capture")
            .header(header::AUTHORIZATION, format!("{scheme} {TOKEN}"))
            .body(Body::empty())
            .unwrap();
        assert_eq!(send(&f.app, req).await.status, StatusCode::CREATED, "{scheme}");
    }
}

/// Issue #16 item 11: the dashboard (and every response) forbids framing and sets a CSP.
#[tokio::test]
async fn responses_carry_security_headers() {
    let f = super::fixture();
    for uri in ["/", "/app.js", "/api/v1/health", "/api/v1/nope"] {
        let resp = tower::ServiceExt::oneshot(
            f.app.clone(),
            Request::get(uri).body(Body::empty()).unwrap(),
        )
        .await
        .unwrap();
        let h = resp.headers();
        assert_eq!(h["x-frame-options"], "DENY", "{uri}");
        let csp = h["content-security-policy"].to_str().unwrap();
        assert!(
            csp.contains("frame-ancestors 'none'") && csp.contains("script-src 'self'"),
            "{csp}"
        );
        assert_eq!(h["x-content-type-options"], "nosniff");
    }
}

/// Issue #16 item 3: 50 requests with 50 KB made-up methods leave `/metrics` small.
#[tokio::test]
async fn made_up_methods_do_not_grow_the_metrics() {
    let f = super::fixture();
    let before = get(&f.app, "/metrics").await.body.len();
    for i in 0..50 {
        let method = Method::from_bytes(format!("X{}", "M".repeat(50_000 + i)).as_bytes()).unwrap();
        let req =
            Request::builder().method(method).uri("/api/v1/health").body(Body::empty()).unwrap();
        send(&f.app, req).await;
    }
    let after = get(&f.app, "/metrics").await;
    let text = String::from_utf8(after.body).unwrap();
    assert!(text.len() < before + 4096, "{before} -> {}", text.len());
    assert!(text.contains(r#"method="other""#), "{text}");
}

/// The OpenAPI document lists every error code the server sends.
#[test]
fn every_error_code_is_in_the_openapi_document() {
    use glint::server::{ApiError, RepoError, OPENAPI_JSON};
    use glint::store::{SceneId, StoreError};
    let spec: Value = serde_json::from_str(OPENAPI_JSON).unwrap();
    let listed: Vec<&str> = spec["components"]["schemas"]["Error"]["properties"]["error"]
        ["properties"]["code"]["enum"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let backend =
        || RepoError::Backend { context: "x", source: StoreError::SceneNotFound(SceneId(1)) };
    let errors = [
        ApiError::Unauthorized,
        ApiError::RouteNotFound,
        ApiError::MethodNotAllowed,
        ApiError::NotFound { what: "x".into() },
        ApiError::BadRequest { message: "x".into() },
        ApiError::PayloadTooLarge,
        ApiError::NoPoseResults { scene_id: SceneId(1) },
        ApiError::CameraUnavailable,
        ApiError::CameraBusy { retry_after_s: 1 },
        ApiError::CameraNotReady { retry_after_s: 1 },
        ApiError::InsufficientStorage,
        ApiError::SceneDamaged { scene: SceneId(1), cause: backend().into() },
        ApiError::IdempotencyKeyReused,
        ApiError::UriTooLong,
        ApiError::HeadersTooLarge,
        ApiError::HeaderTimeout,
        ApiError::TooManyConnections { retry_after_s: 1 },
        ApiError::NoFrame,
        ApiError::Timeout,
        ApiError::internal(backend()),
    ];
    let mut codes: Vec<&str> = errors.iter().map(ApiError::code).collect();
    // The codes of 409/422 answers (server::picks).
    codes.extend([
        "nothing_pickable",
        "unknown_instance",
        "unknown_scene",
        "no_instance_near",
        "tote_empty",
        "pick_unsupported",
    ]);
    for c in codes {
        assert!(listed.contains(&c), "{c} is not in web/openapi.json");
    }
}
