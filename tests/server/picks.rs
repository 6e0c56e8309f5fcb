//! The pick loop through the HTTP API (no sockets): the camera thread of the daemon
//! (`capture_loop` with its command channel) drives a real [`SimCamera`] or a camera that only
//! observes; results are written through the repository API, never invented by the server.
#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers of tests: a failure is a test failure

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::{Method, StatusCode};
use glint::camera::sim::{SimCamera, SimCameraParams};
use glint::camera::{Camera, PickRequest, PickTarget, PickableCamera};
use glint::config::{CaptureConfig, PickConfig};
use glint::picking::PickPolicy;
use glint::results::{ObjectPose, PoseResults, PoseSource};
use glint::server::daemon::{capture_loop, pipeline_loop, CameraCommands, FrameQueue};
use glint::server::{PickWiring, SceneRepository};
use glint::store::SceneId;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde_json::{json, Value};

use super::daemon::FakeCamera;
use super::{authed, capture, fixture, get, next_chunk, open_events, send, Fixture, Reply, TOKEN};

/// Instances in the simulated test tote (small: fast drops and re-settles).
const SIM_INSTANCES: usize = 4;
/// Sim part of the loop test.
const SIM_PART: &str = "zigzag";
/// Seed of the loop test's tote.
const SIM_SEED: u64 = 11;
/// Longest a remaining part may move when one is picked from a settled pile: about the
/// size of the part (it may slide into the gap), far below the tote.
const MAX_SETTLE_DISPLACEMENT_M: f64 = 0.08;

/// A fixture whose pick loop runs on a camera thread, as in the daemon.
struct Loop {
    f: Fixture,
    stop: Arc<AtomicBool>,
    queue: Arc<FrameQueue>,
    threads: Vec<JoinHandle<()>>,
}

impl Drop for Loop {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.queue.close();
        for t in self.threads.drain(..) {
            t.join().unwrap();
        }
    }
}

fn start(camera: Box<dyn Camera>, config: PickConfig) -> Loop {
    let f = fixture();
    let wait = Duration::from_secs(120);
    let (commands, rx) = CameraCommands::channel(wait);
    assert!(f.state.set_picks(PickWiring { config, camera: Arc::new(commands) }));
    let stop = Arc::new(AtomicBool::new(false));
    let queue = Arc::new(FrameQueue::new(2));
    let cfg = CaptureConfig {
        frame_timeout: Duration::from_millis(200),
        frame_queue: 2,
        camera_retry: Duration::from_millis(20),
        sim_layout: Default::default(),
    };
    let camera_thread = {
        let (queue, live, stop) = (queue.clone(), f.live.clone(), stop.clone());
        std::thread::spawn(move || capture_loop(camera, &rx, &queue, &live, &stop, &cfg, wait))
    };
    let pipeline_thread = {
        let (queue, live, stop) = (queue.clone(), f.live.clone(), stop.clone());
        std::thread::spawn(move || pipeline_loop(&queue, &live, &stop))
    };
    let deadline = Instant::now() + Duration::from_secs(300);
    while f.live.latest().is_none() {
        assert!(Instant::now() < deadline, "the camera never delivered a frame");
        std::thread::sleep(Duration::from_millis(20));
    }
    Loop { f, stop, queue, threads: vec![camera_thread, pipeline_thread] }
}

async fn post_pick(f: &Fixture, body: Value) -> Reply {
    let req = authed(Method::POST, "/api/v1/picks", Some(TOKEN), Body::from(body.to_string()));
    send(&f.app, req).await
}

fn sim_camera() -> SimCamera {
    let mut params = SimCameraParams {
        seed: SIM_SEED,
        frame_interval: Duration::from_millis(20),
        refill_when_empty: false,
        ..SimCameraParams::default()
    };
    params.scene.drop.instance_count_min = SIM_INSTANCES;
    params.scene.drop.instance_count_max = SIM_INSTANCES;
    SimCamera::new(glint::parts::by_name(SIM_PART).unwrap().mesh, SIM_PART, params)
}

/// The camera 0.8 m above the base origin looking down (camera z = −base z), rotated.
fn hand_eye() -> Isometry3<f64> {
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
    Isometry3::from_parts(Translation3::new(0.4, -0.1, 0.8), yaw * down)
}

fn gt_results(gt: &[Isometry3<f64>]) -> PoseResults {
    let objects = gt
        .iter()
        .enumerate()
        .map(|(i, p)| ObjectPose::new(1, p, 0.5 + 0.1 * i as f64, PoseSource::GroundTruth))
        .collect();
    PoseResults::new(objects)
}

fn vec3(v: &Value) -> Vector3<f64> {
    let a: Vec<f64> = v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    Vector3::new(a[0], a[1], a[2])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sim_pick_loop_end_to_end() {
    let grasp = Isometry3::translation(0.0, 0.0, 0.01);
    let policy =
        PickPolicy { base_t_cam: hand_eye(), default_obj_t_grasp: grasp, ..PickPolicy::default() };
    let lp = start(Box::new(sim_camera()), PickConfig { policy, ..PickConfig::default() });
    let f = &lp.f;
    // A twin camera with the same seed sees the same tote: the test's ground truth.
    let mut twin = sim_camera();
    twin.open().unwrap();
    let gt = twin.ground_truth().unwrap();
    assert_eq!(gt.len(), SIM_INSTANCES);

    let a = capture(f).await;
    get(&f.app, "/api/v1/next-pick").await.error(StatusCode::CONFLICT, "no_pose_results");
    assert!(f.repo.set_pose_results(SceneId(a), gt_results(&gt)).unwrap());

    // next-pick: the highest score (the last instance), in the base frame, with the grasp.
    let next = get(&f.app, "/api/v1/next-pick").await.json();
    let k = SIM_INSTANCES - 1;
    assert_eq!((next["scene_id"].as_u64(), next["instance"].as_u64()), (Some(a), Some(k as u64)));
    let want = hand_eye() * gt[k];
    assert!((vec3(&next["base_t_obj"]["t_m"]) - want.translation.vector).norm() < 1e-9);
    let want_grasp = (want * grasp).translation.vector;
    assert!((vec3(&next["base_t_grasp"]["t_m"]) - want_grasp).norm() < 1e-9, "{next}");

    // The robot picks it and reports the instance: the sim removes it and re-settles.
    let mut events = f.state.subscribe();
    let r = post_pick(f, json!({"scene_id": a, "instance": k})).await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", String::from_utf8_lossy(&r.body));
    let reply = r.json();
    let outcome = &reply["pick"]["outcome"];
    assert_eq!(outcome["removed_index"], k);
    let counts = (outcome["instances_before"].as_u64(), outcome["instances_after"].as_u64());
    assert_eq!(counts, (Some(4), Some(3)));
    assert!(outcome["match_distance_m"].as_f64().unwrap() < 1e-9);
    let settle = &outcome["settle"];
    assert_eq!(settle["at_rest"], true);
    let moved = settle["max_displacement_m"].as_f64().unwrap();
    assert!(moved <= MAX_SETTLE_DISPLACEMENT_M, "remaining parts moved {moved} m");
    println!("pick + re-settle of {SIM_INSTANCES} parts: {} s", settle["elapsed_s"]);
    let b = reply["scene"]["id"].as_u64().unwrap();
    assert_eq!(reply["pick"]["next_scene_id"], b);
    assert_ne!(b, a);
    assert_ne!(
        f.repo.frame(SceneId(a)).unwrap().unwrap().rgb,
        f.repo.frame(SceneId(b)).unwrap().unwrap().rgb
    );
    // Deterministic for the seed: the twin's pick re-settles identically.
    let twin_out = twin.pick(&PickRequest { target: PickTarget::SimInstance { index: k } });
    let twin_out = twin_out.unwrap();
    assert_eq!(settle["steps"], twin_out.settle.steps);
    assert_eq!(moved, twin_out.settle.max_displacement_m);
    let gt2 = twin.ground_truth().unwrap();
    assert_eq!(gt2.len(), SIM_INSTANCES - 1);
    // Events: the new scene, then the pick.
    let kinds: Vec<String> = std::iter::from_fn(|| events.try_recv().ok())
        .map(|e| serde_json::to_value(&e).unwrap()["kind"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(kinds, ["created", "picked"]);

    // Second pick reported as a base-frame position 3 mm off instance 0.
    let at = hand_eye() * Point3::from(gt2[0].translation.vector) + Vector3::new(0.003, 0.0, 0.0);
    let r = post_pick(f, json!({"scene_id": b, "position_m": [at.x, at.y, at.z]})).await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", String::from_utf8_lossy(&r.body));
    let o = &r.json()["pick"]["outcome"];
    assert_eq!((o["removed_index"].as_u64(), o["instances_after"].as_u64()), (Some(0), Some(2)));
    assert!((o["match_distance_m"].as_f64().unwrap() - 0.003).abs() < 1e-9);
    let c = r.json()["scene"]["id"].as_u64().unwrap();

    // Refusals: nothing near, an unknown sim instance.
    let far = post_pick(f, json!({"scene_id": c, "position_m": [9.0, 9.0, 9.0]})).await;
    let msg = far.error(StatusCode::UNPROCESSABLE_ENTITY, "no_instance_near");
    assert!(msg.contains("no instance within 0.02 m"), "{msg}");
    let bad = post_pick(f, json!({"scene_id": c, "sim_instance": 7})).await;
    bad.error(StatusCode::UNPROCESSABLE_ENTITY, "unknown_instance");

    // The list, newest first.
    let list = get(&f.app, "/api/v1/picks").await.json();
    assert_eq!(list["total"], 2);
    assert_eq!(
        (list["picks"][0]["scene_id"].as_u64(), list["picks"][1]["scene_id"].as_u64()),
        (Some(b), Some(a))
    );

    // Empty the tote: the last picks work, then the empty tote is a 409.
    for _ in 0..2 {
        let r = post_pick(f, json!({"scene_id": c, "sim_instance": 0})).await;
        assert_eq!(r.status, StatusCode::CREATED, "{}", String::from_utf8_lossy(&r.body));
    }
    post_pick(f, json!({"scene_id": c, "sim_instance": 0}))
        .await
        .error(StatusCode::CONFLICT, "tote_empty");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn observing_camera_records_robot_picks() {
    let lp = start(Box::new(FakeCamera::new(Duration::from_millis(5), 0)), PickConfig::default());
    let f = &lp.f;
    let a = capture(f).await;
    let mut stream = open_events(&f.app).await;

    // A robot pick on a camera that only observes: recorded, a new scene captured.
    let r = post_pick(f, json!({"scene_id": a, "position_m": [0.0, 0.0, 0.6], "frame": "camera"}))
        .await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", String::from_utf8_lossy(&r.body));
    let v = r.json();
    assert!(v["pick"]["outcome"].is_null());
    assert_eq!(v["pick"]["cam_t_obj_m"], json!([0.0, 0.0, 0.6]));
    let b = v["scene"]["id"].as_u64().unwrap();
    assert_eq!(v["pick"]["next_scene_id"], b);
    let mut seen = String::new();
    while !seen.contains("event: pick") {
        seen.push_str(&next_chunk(&mut stream).await);
    }
    assert!(seen.contains("event: scene_created"), "{seen}");

    // A failed grasp is recorded too.
    let r =
        post_pick(f, json!({"scene_id": b, "position_m": [0.0, 0.0, 0.6], "success": false})).await;
    assert_eq!(r.status, StatusCode::CREATED);
    assert_eq!(r.json()["pick"]["success"], false);

    // Only a simulating camera acts out an explicit instance.
    let r = post_pick(f, json!({"scene_id": a, "sim_instance": 0})).await;
    r.error(StatusCode::CONFLICT, "pick_unsupported");
    // A results instance needs results; then it must exist.
    post_pick(f, json!({"scene_id": a, "instance": 0}))
        .await
        .error(StatusCode::CONFLICT, "no_pose_results");
    f.repo.set_pose_results(SceneId(a), PoseResults::new(Vec::new())).unwrap();
    post_pick(f, json!({"scene_id": a, "instance": 0}))
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY, "unknown_instance");
    let msg = post_pick(f, json!({"scene_id": 999, "position_m": [0.0, 0.0, 0.5]}))
        .await
        .error(StatusCode::UNPROCESSABLE_ENTITY, "unknown_scene");
    assert_eq!(msg, "scene 999 does not exist");

    // Malformed bodies are 400 with a message; a missing token is 401.
    for body in [
        "{",
        "{}",
        "[]",
        r#"{"scene_id": -1, "sim_instance": 0}"#,
        r#"{"scene_id": 1}"#,
        r#"{"scene_id": 1, "instance": 0, "sim_instance": 0}"#,
        r#"{"scene_id": 1, "position_m": [0, 0]}"#,
        r#"{"scene_id": 1, "position_m": ["x", 0, 0]}"#,
        r#"{"scene_id": 1, "position_m": [0, 0, 1], "frame": "world"}"#,
        r#"{"scene_id": 1, "sim_instance": 0, "bogus": 1}"#,
    ] {
        let req = authed(Method::POST, "/api/v1/picks", Some(TOKEN), Body::from(body));
        let r = send(&f.app, req).await;
        let msg = r.error(StatusCode::BAD_REQUEST, "bad_request");
        assert!(!msg.is_empty(), "{body}");
    }
    for token in [None, Some("wrong")] {
        let body = Body::from(json!({"scene_id": a, "sim_instance": 0}).to_string());
        let r = send(&f.app, authed(Method::POST, "/api/v1/picks", token, body)).await;
        r.error(StatusCode::UNAUTHORIZED, "unauthorized");
    }
    let list = get(&f.app, "/api/v1/picks?limit=1").await.json();
    assert_eq!((list["total"].as_u64(), list["picks"].as_array().unwrap().len()), (Some(2), 1));
    assert_eq!(list["picks"][0]["success"], false);
    get(&f.app, "/api/v1/picks?limit=0").await.error(StatusCode::BAD_REQUEST, "bad_request");
}

#[tokio::test]
async fn picks_need_a_camera() {
    let f = fixture();
    let body = Body::from(json!({"scene_id": 1, "sim_instance": 0}).to_string());
    let r = send(&f.app, authed(Method::POST, "/api/v1/picks", Some(TOKEN), body)).await;
    r.error(StatusCode::SERVICE_UNAVAILABLE, "camera_unavailable");
}
