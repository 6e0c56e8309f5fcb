//! The daemon over a real socket: a fake camera streams, the API reports fps, a capture
//! stores a scene, and the shutdown future stops everything within the drain timeout.
//! Also: the shipped example config parses into the documented defaults.
#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers of tests: a failure is a test failure

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::time::{Duration, Instant};

use glint::camera::{
    Camera, CameraError, CameraIntrinsics, CameraState, DeviceInfo, Extrinsics, Frame,
};
use glint::config::{self, Config};
use glint::server::daemon::serve;
use glint::server::{MemoryRepository, SceneRepository};
use serde_json::Value;

use super::{frame, TOKEN};

/// Streams a small frame every `period`; fails `open` the first `open_failures` times.
pub struct FakeCamera {
    state: CameraState,
    info: DeviceInfo,
    intrinsics: CameraIntrinsics,
    period: Duration,
    open_failures: u32,
    counter: u64,
}

impl FakeCamera {
    pub fn new(period: Duration, open_failures: u32) -> Self {
        let f = frame(16, 12);
        Self {
            state: CameraState::Idle,
            info: DeviceInfo {
                name: "fake".into(),
                product_id: 0,
                serial: "0001".into(),
                firmware: String::new(),
                location: "test".into(),
            },
            intrinsics: CameraIntrinsics {
                color: f.color_intrinsics,
                depth: f.depth_intrinsics,
                color_t_depth: Extrinsics::identity(),
            },
            period,
            open_failures,
            counter: 0,
        }
    }
}

impl Camera for FakeCamera {
    fn open(&mut self) -> Result<(), CameraError> {
        if self.open_failures > 0 {
            self.open_failures -= 1;
            return Err(CameraError::NotFound("fake camera not plugged in yet".into()));
        }
        self.state = CameraState::Opened;
        Ok(())
    }
    fn start(&mut self) -> Result<(), CameraError> {
        self.state = CameraState::Streaming;
        Ok(())
    }
    fn next_frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError> {
        std::thread::sleep(self.period.min(timeout));
        self.counter += 1;
        let mut f = frame(16, 12);
        f.frame_counter = self.counter;
        Ok(Some(f))
    }
    fn stop(&mut self) -> Result<(), CameraError> {
        self.state = glint::camera::stopped_state(self.state);
        Ok(())
    }
    fn state(&self) -> CameraState {
        self.state
    }
    fn device_info(&self) -> Result<&DeviceInfo, CameraError> {
        Ok(&self.info)
    }
    fn intrinsics(&self) -> Result<&CameraIntrinsics, CameraError> {
        Ok(&self.intrinsics)
    }
    fn depth_scale(&self) -> Result<f32, CameraError> {
        Ok(0.001)
    }
}

/// One HTTP/1.1 request over a fresh connection; returns (status, body).
fn http(addr: SocketAddr, method: &str, path: &str, token: Option<&str>) -> (u16, String) {
    http_json(addr, method, path, token, "")
}

/// [`http`] with a JSON body.
pub fn http_json(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: &str,
) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let auth = token.map(|t| format!("Authorization: Bearer {t}\r\n")).unwrap_or_default();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: x\r\n{auth}Content-Type: application/json\r\n\
         Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).unwrap();
    let text = String::from_utf8_lossy(&raw).into_owned();
    let status = text.split(' ').nth(1).unwrap().parse().unwrap();
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default();
    (status, body)
}

fn test_config() -> Config {
    Config::from_toml_str(&format!(
        "[server]\nauth_token = \"{TOKEN}\"\ndrain_timeout_s = 2.0\n[capture]\nframe_timeout_ms = 100\nframe_queue = 2\ncamera_retry_ms = 20\n"
    ))
    .unwrap()
}

#[test]
fn daemon_streams_captures_and_shuts_down() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let repo = Arc::new(MemoryRepository::new());
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let listener = rt.block_on(tokio::net::TcpListener::bind("127.0.0.1:0")).unwrap();
    let addr = listener.local_addr().unwrap();
    let config = test_config();
    let camera = Box::new(FakeCamera::new(Duration::from_millis(10), 2));
    let repo_dyn: Arc<dyn SceneRepository> = repo.clone();
    let daemon = rt.spawn(async move {
        serve(listener, &config, camera, repo_dyn, async {
            let _ = stop_rx.await;
        })
        .await
    });

    // The camera opens after two failed attempts and streams at ~100 fps.
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        let (code, body) = http(addr, "GET", "/api/v1/status", None);
        assert_eq!(code, 200);
        let v: Value = serde_json::from_str(&body).unwrap();
        if v["camera"]["fps"].as_f64().unwrap() > 5.0 {
            break v;
        }
        assert!(Instant::now() < deadline, "camera never streamed: {v}");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(status["camera"]["state"]["state"], "streaming");
    assert!(status["camera"]["errors_total"].as_u64().unwrap() >= 2);
    assert_eq!(status["camera"]["device"], "fake (serial 0001)");

    let (code, _) = http(addr, "POST", "/api/v1/capture", None);
    assert_eq!(code, 401);
    let (code, body) = http(addr, "POST", "/api/v1/capture", Some(TOKEN));
    assert_eq!(code, 201, "{body}");
    assert_eq!(repo.list(0, 10).unwrap().total, 1);
    let (code, _) = http(addr, "GET", "/api/v1/live/depth.png", None);
    assert_eq!(code, 200);

    // An open event stream must not hold the shutdown up until the drain timeout.
    let mut sse = TcpStream::connect(addr).unwrap();
    write!(sse, "GET /api/v1/events HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    sse.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut head = [0u8; 256];
    let n = sse.read(&mut head).unwrap();
    assert!(String::from_utf8_lossy(&head[..n]).contains("text/event-stream"));

    let t0 = Instant::now();
    stop_tx.send(()).unwrap();
    rt.block_on(daemon).unwrap().unwrap();
    // Below the 2 s drain timeout: the stream ended instead of being cut off.
    assert!(t0.elapsed() < Duration::from_millis(1500), "shutdown took {:?}", t0.elapsed());
    assert!(TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_err());
}

#[test]
fn example_config_is_valid_and_matches_defaults() {
    let path = crate::support::repo_root().join("systemd/glint.example.toml");
    // As shipped, the placeholder token is refused with a hint how to make one.
    match Config::load(&path) {
        Err(config::ConfigError::Invalid { key: "server.auth_token", problem }) => {
            assert!(problem.contains("openssl rand -hex 32"), "{problem}");
        }
        other => panic!("the example's placeholder token was accepted: {other:?}"),
    }
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains(config::EXAMPLE_TOKEN_PLACEHOLDER));
    let c = Config::from_toml_str(&text.replace(config::EXAMPLE_TOKEN_PLACEHOLDER, TOKEN)).unwrap();
    assert_eq!(c.pick, config::PickConfig::default());
    assert_eq!(c.server.listen, config::DEFAULT_LISTEN.parse().unwrap());
    assert_eq!(c.server.body_limit_bytes, config::DEFAULT_BODY_LIMIT_BYTES);
    assert_eq!(
        c.server.request_timeout,
        Duration::from_secs_f64(config::DEFAULT_REQUEST_TIMEOUT_S)
    );
    assert_eq!(c.server.drain_timeout, Duration::from_secs_f64(config::DEFAULT_DRAIN_TIMEOUT_S));
    assert_eq!(c.server.event_buffer, config::DEFAULT_EVENT_BUFFER);
    assert_eq!(c.capture.frame_timeout, Duration::from_millis(config::DEFAULT_FRAME_TIMEOUT_MS));
    assert_eq!(c.capture.frame_queue, config::DEFAULT_FRAME_QUEUE);
    assert_eq!(c.capture.camera_retry, Duration::from_millis(config::DEFAULT_CAMERA_RETRY_MS));
    assert_eq!(c.store.path, std::path::PathBuf::from(config::DEFAULT_STORE_PATH));
    let defaults = Config::from_toml_str(&format!("[server]\nauth_token = \"{TOKEN}\"\n")).unwrap();
    assert_eq!(c.server, defaults.server);
    assert_eq!(c.store, defaults.store);
    assert_eq!(c.capture, defaults.capture);
}

#[test]
fn service_unit_has_the_hardening_asked_for() {
    let unit =
        std::fs::read_to_string(crate::support::repo_root().join("systemd/glint.service")).unwrap();
    for line in [
        "Type=notify",
        "Restart=on-failure",
        "User=glint",
        "ProtectSystem=strict",
        "ProtectHome=yes",
        "PrivateTmp=yes",
        "NoNewPrivileges=yes",
        "DeviceAllow=char-video4linux rw",
        "DeviceAllow=char-usb_device rw",
        "SupplementaryGroups=video plugdev",
        "StateDirectory=glint",
        "WatchdogSec=",
        "LimitNOFILE=",
        "RestartPreventExitStatus=65",
    ] {
        assert!(unit.lines().any(|l| l.trim().starts_with(line)), "missing {line}");
    }
}
