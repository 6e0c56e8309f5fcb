//! Issue 15 end to end on the sim camera over a real socket: the daemon prepares small
//! templates, a capture is reasoned about (SSE `poses_ready`, `/status`, `/metrics`),
//! `next-pick` offers a pose inside the bin box near a ground-truth pose with a grasp and a
//! pre-grasp, the pick is acted out, and its feedback is stored (bad feedback: clear 4xx).

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::sync::Arc;
use std::time::{Duration, Instant};

use glint::camera::sim::{SimCamera, SimCameraParams};
use glint::camera::Camera;
use glint::config::Config;
use glint::parts;
use glint::picking::policy::bin_around;
use glint::results::PoseResults;
use glint::server::daemon::serve_with_parts;
use glint::server::{MemoryRepository, SceneRepository};
use glint::sim::scene::SceneParams;
use nalgebra::{Isometry3, Point3, Vector3};
use serde_json::Value;

use super::daemon::http_json as http;
use super::TOKEN;

/// The sim camera's height above the tote floor (one template distance covers it).
const CAMERA_HEIGHT_M: f64 = 0.6;
/// The hand-eye transform: the camera 1 m above the base origin, looking down.
const BASE_Z_OF_CAMERA_M: f64 = 1.0;
/// Margin of the bin box around the ground-truth origins, metres.
const BIN_MARGIN_M: f64 = 0.04;
/// An offered pose is "near" a ground-truth pose within this distance, metres.
const NEAR_GT_M: f64 = 0.01;
/// Everything in this test must happen well within a minute.
const DEADLINE: Duration = Duration::from_secs(50);

fn sim_params() -> SimCameraParams {
    let mut scene = SceneParams::default();
    scene.drop.instance_count_min = 4;
    scene.drop.instance_count_max = 5;
    scene.camera.height_min_m = CAMERA_HEIGHT_M;
    scene.camera.height_max_m = CAMERA_HEIGHT_M;
    SimCameraParams {
        scene,
        frame_interval: Duration::from_millis(100),
        seed: 3,
        ..SimCameraParams::default()
    }
}

fn base_t_cam() -> Isometry3<f64> {
    let flip = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    Isometry3::from_parts(nalgebra::Translation3::new(0.0, 0.0, BASE_Z_OF_CAMERA_M), flip)
}

fn config(bin: &glint::picking::BinBox, cache: &std::path::Path, extra_reason: &str) -> Config {
    let f = |v: [f64; 3]| format!("[{}, {}, {}]", v[0], v[1], v[2]);
    Config::from_toml_str(&format!(
        "[server]\nauth_token = \"{TOKEN}\"\ndrain_timeout_s = 2.0\n\
         [capture]\nframe_timeout_ms = 200\n\
         [pick]\nbase_t_cam = {{ r = [1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0], \
         t_m = [0.0, 0.0, {BASE_Z_OF_CAMERA_M}] }}\n\
         bin_box = {{ min_m = {}, max_m = {} }}\n\
         min_visible_fraction = 0.3\nmax_rotation_sigma_rad = 3.0\nmax_translation_sigma_m = 0.1\n\
         [reason]\ntemplate_subdivisions = 2\ntemplate_in_plane_step_deg = 30.0\n\
         template_distances_m = [0.57]\nouter_iterations = 2\ncem_iterations = 3\nsamples = 30\n\
         template_cache_dir = \"{}\"\n{extra_reason}",
        f(bin.min_m),
        f(bin.max_m),
        cache.display()
    ))
    .unwrap()
}

fn json(body: &str) -> Value {
    serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {body}"))
}

fn point(v: &Value) -> Point3<f64> {
    Point3::new(v[0].as_f64().unwrap(), v[1].as_f64().unwrap(), v[2].as_f64().unwrap())
}

#[test]
fn daemon_poses_the_sim_tote_offers_a_pick_and_takes_feedback() {
    let started = Instant::now();
    let part = parts::by_name("hex_nut").unwrap();
    // The tote the daemon's camera will show, from a twin camera (same seed, same drop).
    let mut twin = SimCamera::new(part.mesh.clone(), "hex_nut", sim_params());
    twin.open().unwrap();
    let gt_cam = twin.ground_truth().unwrap();
    let gt_base: Vec<Point3<f64>> =
        gt_cam.iter().map(|g| base_t_cam() * g * Point3::origin()).collect();
    let bin = bin_around(&gt_base, BIN_MARGIN_M).unwrap();

    let cache = tempfile::tempdir().unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let repo = Arc::new(MemoryRepository::new());
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let listener = rt.block_on(tokio::net::TcpListener::bind("127.0.0.1:0")).unwrap();
    let addr = listener.local_addr().unwrap();
    let config = config(&bin, cache.path(), "");
    let camera = Box::new(SimCamera::new(part.mesh.clone(), "hex_nut", sim_params()));
    let repo_dyn: Arc<dyn SceneRepository> = repo.clone();
    let daemon = rt.spawn(async move {
        serve_with_parts(listener, &config, camera, vec![part], repo_dyn, async {
            let _ = stop_rx.await;
        })
        .await
    });

    // Templates are prepared in the background; /status shows it.
    let status = loop {
        let (code, body) = http(addr, "GET", "/api/v1/status", None, "");
        assert_eq!(code, 200, "{body}");
        let v = json(&body);
        let r = &v["reasoning"];
        assert_ne!(r["templates"], "failed", "{v}");
        if r["templates"] == "ready" && v["camera"]["fps"].as_f64().unwrap_or(0.0) > 0.0 {
            break v;
        }
        assert!(started.elapsed() < DEADLINE, "templates never ready: {v}");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(status["reasoning"]["mode"], "full");
    assert_eq!(status["reasoning"]["parts_ready"], 1);

    // Next-pick before any results: 409 with its code.
    let (code, body) = http(addr, "GET", "/api/v1/next-pick", None, "");
    assert!(code == 404 || code == 409, "{code} {body}");

    let mut sse = TcpStream::connect(addr).unwrap();
    write!(sse, "GET /api/v1/events HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    sse.set_read_timeout(Some(DEADLINE)).unwrap();
    let mut sse = BufReader::new(sse);

    let (code, body) = http(addr, "POST", "/api/v1/capture", Some(TOKEN), "");
    assert_eq!(code, 201, "{body}");
    let scene_id = json(&body)["id"].as_u64().unwrap();

    // SSE poses_ready for that scene.
    let mut line = String::new();
    let ready = loop {
        line.clear();
        assert!(sse.read_line(&mut line).unwrap() > 0, "event stream ended");
        if line.starts_with("event: poses_ready") {
            line.clear();
            sse.read_line(&mut line).unwrap();
            break json(line.trim_start_matches("data:").trim());
        }
        assert!(started.elapsed() < DEADLINE, "no poses_ready");
    };
    assert_eq!(ready["scene_id"], scene_id, "{ready}");
    assert!(ready["poses"].as_u64().unwrap() >= 1, "{ready}");

    let (_, body) = http(addr, "GET", "/api/v1/status", None, "");
    let r = &json(&body)["reasoning"];
    assert_eq!(r["last_scene_id"], scene_id, "{r}");
    assert!(r["last_seconds"].as_f64().unwrap() > 0.0, "{r}");
    let (_, metrics) = http(addr, "GET", "/metrics", None, "");
    assert!(metrics.contains("glint_reasoning_seconds_count{stage=\"total\"} 1"), "{metrics}");
    assert!(metrics.contains("glint_reasoning_seconds_bucket{stage=\"icp\""), "{metrics}");

    // The stored results carry scores, spreads and timings.
    let stored = repo.pose_results(glint::store::SceneId(scene_id)).unwrap().unwrap();
    assert!(stored.objects.iter().all(|o| o.uncertainty.is_some()));
    assert!(stored.diagnostics.as_ref().is_some_and(|d| !d.stages.is_empty()));

    // Next pick: inside the bin box, near a GT pose, grasp and pre-grasp above it.
    let (code, body) = http(addr, "GET", "/api/v1/next-pick", None, "");
    assert_eq!(code, 200, "{body}");
    let pick = json(&body);
    assert_eq!(pick["scene_id"], scene_id);
    let obj = point(&pick["base_t_obj"]["t_m"]);
    assert!(bin.contains(&obj), "{obj:?} outside {bin:?}");
    let near = gt_base.iter().map(|g| (g - obj).norm()).fold(f64::INFINITY, f64::min);
    assert!(near < NEAR_GT_M, "offered pose {near} m from the nearest GT pose");
    let grasp = point(&pick["base_t_grasp"]["t_m"]);
    let pre = point(&pick["base_t_pregrasp"]["t_m"]);
    assert!(pre.z > grasp.z + 0.05, "pre-grasp {pre:?} not above the grasp {grasp:?}");
    assert!(pick["uncertainty"]["rotation_sigma_rad"].is_number(), "{pick}");
    assert!(pick["rejected"].is_object(), "{pick}");

    // The dashboard's view of it: per pose the verdict (null = the offered pick), the stage
    // timings, and the overlay PNG (issue 15 item 6).
    let instance = pick["instance"].as_u64().unwrap();
    let (code, body) = http(addr, "GET", &format!("/api/v1/scenes/{scene_id}/poses"), None, "");
    assert_eq!(code, 200, "{body}");
    let poses = json(&body);
    let verdicts = poses["not_picked_because"].as_array().unwrap();
    assert_eq!(verdicts.len(), poses["objects"].as_array().unwrap().len(), "{poses}");
    assert!(verdicts[instance as usize].is_null(), "{poses}");
    assert_eq!(verdicts.iter().filter(|v| v.is_null()).count(), 1, "{poses}");
    assert!(!poses["diagnostics"]["stages"].as_array().unwrap().is_empty(), "{poses}");
    for uri in [format!("/api/v1/scenes/{scene_id}/overlay.png"), "/api/v1/live/overlay.png".into()]
    {
        let (code, body) = http(addr, "GET", &uri, None, "");
        assert_eq!(code, 200, "{uri}: {body}");
        assert!(body.contains("IHDR"), "{uri} is not a PNG");
        // The mask layer (issue #17): the masks this scene was reasoned with, here the sim
        // camera's own ([reason] masks = "auto").
        let (code, masked) = http(addr, "GET", &format!("{uri}?layer=masks"), None, "");
        assert_eq!(code, 200, "{uri}?layer=masks: {masked}");
        assert!(masked.contains("IHDR") && masked != body, "{uri}: the mask layer is missing");
        let (code, bad) = http(addr, "GET", &format!("{uri}?layer=bogus"), None, "");
        assert_eq!(code, 400, "{uri}?layer=bogus: {bad}");
    }
    let (_, body) = http(addr, "GET", "/api/v1/status", None, "");
    assert_eq!(json(&body)["reasoning"]["masks"], "camera", "{body}");

    // Act it out (the sim removes the instance) and report a failed grasp.
    let (code, body) = http(
        addr,
        "POST",
        "/api/v1/picks",
        Some(TOKEN),
        &format!("{{\"scene_id\": {scene_id}, \"instance\": {instance}}}"),
    );
    assert_eq!(code, 201, "{body}");
    let pick_id = json(&body)["pick_id"].as_str().unwrap().to_string();
    assert_eq!(pick_id, format!("{scene_id}-0"));

    // The frame after the pick is reasoned incrementally from this scene's result (DESIGN
    // §5.5): the picked part's mask is gone.
    let next_scene = loop {
        line.clear();
        assert!(sse.read_line(&mut line).unwrap() > 0, "event stream ended");
        if line.starts_with("event: poses_ready") {
            line.clear();
            sse.read_line(&mut line).unwrap();
            let v = json(line.trim_start_matches("data:").trim());
            if v["scene_id"] != scene_id {
                break v["scene_id"].as_u64().unwrap();
            }
        }
        assert!(started.elapsed() < DEADLINE, "no poses_ready after the pick");
    };
    let after = repo.pose_results(glint::store::SceneId(next_scene)).unwrap().unwrap();
    let d = after.diagnostics.as_ref().unwrap();
    assert_eq!(d.mode, glint::results::ReasoningMode::Incremental, "{}", d.note);
    let changes = d.changes.unwrap();
    // Nothing moved but the picked part: the rest kept or refined, none re-localised.
    assert!(changes.removed >= 1 && changes.kept + changes.refined >= 1, "{changes:?}");
    assert_eq!((changes.relocalized, changes.new), (0, 0), "{changes:?}");
    let (_, body) = http(addr, "GET", "/api/v1/status", None, "");
    assert_eq!(json(&body)["reasoning"]["mode"], "incremental", "{body}");

    let path = format!("/api/v1/picks/{pick_id}/result");
    let ok = "{\"result\": \"failure\"}";
    let (code, body) = http(addr, "POST", &path, None, ok);
    assert_eq!(code, 401, "{body}");
    assert!(json(&body)["error"]["code"].is_string(), "{body}");
    for bad in ["{\"result\": \"maybe\"}", "{\"outcome\": \"success\"}", "[1]", "not json"] {
        let (code, body) = http(addr, "POST", &path, Some(TOKEN), bad);
        assert_eq!(code, 400, "{bad}: {body}");
        assert_eq!(json(&body)["error"]["code"], "bad_request", "{body}");
    }
    let (code, body) = http(addr, "POST", "/api/v1/picks/nope/result", Some(TOKEN), ok);
    assert_eq!(code, 400, "{body}");
    let (code, body) = http(addr, "POST", "/api/v1/picks/999-0/result", Some(TOKEN), ok);
    assert_eq!(code, 404, "{body}");
    let (code, body) = http(addr, "POST", &path, Some(TOKEN), ok);
    assert_eq!(code, 200, "{body}");
    assert_eq!(json(&body)["pick"]["feedback"]["result"], "failure", "{body}");
    let (_, body) = http(addr, "GET", "/api/v1/picks", None, "");
    assert_eq!(json(&body)["picks"][0]["feedback"]["result"], "failure", "{body}");

    stop_tx.send(()).unwrap();
    rt.block_on(daemon).unwrap().unwrap();
    assert!(started.elapsed() < DEADLINE, "took {:?}", started.elapsed());
}

/// Starts the daemon on the sim tote with `extra_reason` appended to `[reason]`; returns
/// the runtime, address, stop sender and join handle.
fn start_daemon(
    extra_reason: &str,
    cache: &std::path::Path,
    repo: Arc<MemoryRepository>,
) -> (
    tokio::runtime::Runtime,
    std::net::SocketAddr,
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<Result<(), glint::server::daemon::DaemonError>>,
) {
    let part = parts::by_name("hex_nut").unwrap();
    let mut twin = SimCamera::new(part.mesh.clone(), "hex_nut", sim_params());
    twin.open().unwrap();
    let gt_base: Vec<Point3<f64>> =
        twin.ground_truth().unwrap().iter().map(|g| base_t_cam() * g * Point3::origin()).collect();
    let bin = bin_around(&gt_base, BIN_MARGIN_M).unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let listener = rt.block_on(tokio::net::TcpListener::bind("127.0.0.1:0")).unwrap();
    let addr = listener.local_addr().unwrap();
    let config = config(&bin, cache, extra_reason);
    let camera = Box::new(SimCamera::new(part.mesh.clone(), "hex_nut", sim_params()));
    let repo_dyn: Arc<dyn SceneRepository> = repo;
    let daemon = rt.spawn(async move {
        serve_with_parts(listener, &config, camera, vec![part], repo_dyn, async {
            let _ = stop_rx.await;
        })
        .await
    });
    (rt, addr, stop_tx, daemon)
}

/// A daemon with a `[reason]` model that cannot be loaded: reasoning is off, and the error
/// in /status (returned) names the model.
fn startup_error(extra_reason: &str, cache: &std::path::Path, started: Instant) -> String {
    let (rt, addr, stop_tx, daemon) =
        start_daemon(extra_reason, cache, Arc::new(MemoryRepository::new()));
    let error = loop {
        let (_, body) = http(addr, "GET", "/api/v1/status", None, "");
        let v = json(&body);
        if v["reasoning"]["templates"] == "failed" {
            break v["reasoning"]["error"].as_str().unwrap_or_default().to_string();
        }
        assert_ne!(v["reasoning"]["templates"], "ready", "a broken model was skipped: {v}");
        assert!(started.elapsed() < DEADLINE, "no failure reported: {v}");
        std::thread::sleep(Duration::from_millis(50));
    };
    stop_tx.send(()).unwrap();
    rt.block_on(daemon).unwrap().unwrap();
    error
}

/// A daemon with `extra_reason` that captures one scene and reasons about it: the stored
/// results, and the address while it still runs (stopped by the returned closure).
fn reason_one_scene(
    extra_reason: &str,
    cache: &std::path::Path,
    started: Instant,
) -> (PoseResults, glint::store::SceneId, std::net::SocketAddr, impl FnOnce()) {
    let repo = Arc::new(MemoryRepository::new());
    let (rt, addr, stop_tx, daemon) = start_daemon(extra_reason, cache, repo.clone());
    loop {
        let (_, body) = http(addr, "GET", "/api/v1/status", None, "");
        let v = json(&body);
        assert_ne!(v["reasoning"]["templates"], "failed", "{v}");
        if v["reasoning"]["templates"] == "ready"
            && v["camera"]["fps"].as_f64().unwrap_or(0.0) > 0.0
        {
            break;
        }
        assert!(started.elapsed() < 2 * DEADLINE, "templates never ready: {v}");
        std::thread::sleep(Duration::from_millis(100));
    }
    let (code, body) = http(addr, "POST", "/api/v1/capture", Some(TOKEN), "");
    assert_eq!(code, 201, "{body}");
    let scene = glint::store::SceneId(json(&body)["id"].as_u64().unwrap());
    let stored = loop {
        if let Some(r) = repo.pose_results(scene).unwrap() {
            break r;
        }
        assert!(started.elapsed() < 2 * DEADLINE, "the scene was never reasoned about");
        std::thread::sleep(Duration::from_millis(100));
    };
    let stop = move || {
        stop_tx.send(()).unwrap();
        rt.block_on(daemon).unwrap().unwrap();
    };
    (stored, scene, addr, stop)
}

#[test]
fn daemon_votes_with_the_configured_metric_and_refuses_a_broken_one() {
    let started = Instant::now();
    let cache = tempfile::tempdir().unwrap();
    let lib = crate::support::ort_library();
    // A metric that cannot be loaded: reasoning is off, /status names the model.
    let broken = format!(
        "metric_model = \"/nonexistent/metric.onnx\"\nmetric_ort_library = \"{}\"\n",
        lib.display()
    );
    let error = startup_error(&broken, cache.path(), started);
    assert!(error.contains("/nonexistent/metric.onnx"), "{error}");

    // The shipped model: the stored poses are the vote's, with the votes kept.
    let model = crate::support::repo_root().join("models/metric/metric_fp32.onnx");
    let good = format!(
        "metric_model = \"{}\"\nmetric_ort_library = \"{}\"\n",
        model.display(),
        lib.display()
    );
    let (stored, _, _, stop) = reason_one_scene(&good, cache.path(), started);
    assert!(!stored.objects.is_empty());
    use glint::results::PoseSource;
    for o in &stored.objects {
        assert!(o.candidates.iter().all(|c| c.votes.is_some()), "{o:?}");
        let voted = o.candidates.iter().any(|c| c.votes.is_some_and(|v| v > 0));
        let want = if voted { PoseSource::MoprMetric } else { PoseSource::Mopr };
        assert_eq!(o.source, want, "{o:?}");
    }
    assert!(stored.objects.iter().any(|o| o.source == PoseSource::MoprMetric));
    stop();
}

/// Issue #17 item 6: with `masks = "model"` the daemon segments every frame (here the sim
/// camera's, which has its own masks too) with the shipped segmenter before reasoning, and
/// says so in /status; a model that cannot be loaded keeps reasoning off with its path.
#[test]
fn daemon_segments_frames_with_the_learned_model() {
    let started = Instant::now();
    let cache = tempfile::tempdir().unwrap();
    let lib = crate::support::ort_library();
    let broken = format!(
        "masks = \"model\"\nsegment_model = \"/nonexistent/segment.onnx\"\n\
         segment_ort_library = \"{}\"\n",
        lib.display()
    );
    let error = startup_error(&broken, cache.path(), started);
    assert!(error.contains("/nonexistent/segment.onnx"), "{error}");

    let model = crate::support::repo_root().join("models/segment/segment_fp32.onnx");
    let good = format!(
        "masks = \"model\"\nsegment_model = \"{}\"\nsegment_ort_library = \"{}\"\n",
        model.display(),
        lib.display()
    );
    let (stored, scene, addr, stop) = reason_one_scene(&good, cache.path(), started);
    assert!(!stored.objects.is_empty(), "no pose from the segmenter's masks: {stored:?}");
    let (_, body) = http(addr, "GET", "/api/v1/status", None, "");
    assert_eq!(json(&body)["reasoning"]["masks"], "model", "{body}");
    let uri = format!("/api/v1/scenes/{scene}/overlay.png?layer=masks");
    let (code, png) = http(addr, "GET", &uri, None, "");
    assert!(code == 200 && png.contains("IHDR"), "{uri}: {code}");
    stop();
}
