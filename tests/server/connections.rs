//! Issue #16 over real sockets: malformed and oversized HTTP gets the JSON error shape,
//! silent, slowloris and idle connections are closed on time, the connection limit answers
//! a JSON 503 instead of hanging, and a port in use names `server.listen`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers of tests: a failure is a test failure

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::time::{Duration, Instant};

use glint::config::Config;
use glint::server::daemon::{bind, serve, LISTEN_CONFIG_KEY};
use glint::server::{MemoryRepository, SceneRepository};
use serde_json::Value;

use super::daemon::FakeCamera;
use super::TOKEN;

/// A running daemon on 127.0.0.1 with `extra` `[server]` keys; stops when dropped.
struct Daemon {
    addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    rt: tokio::runtime::Runtime,
    task: Option<tokio::task::JoinHandle<Result<(), glint::server::DaemonError>>>,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.task.take() {
            let _ = self.rt.block_on(t);
        }
    }
}

fn daemon(extra: &str) -> Daemon {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let config = Config::from_toml_str(&format!(
        "[server]\nauth_token = \"{TOKEN}\"\ndrain_timeout_s = 2.0\n{extra}\n[capture]\n\
         frame_timeout_ms = 100\n"
    ))
    .unwrap();
    let listener = rt.block_on(tokio::net::TcpListener::bind("127.0.0.1:0")).unwrap();
    let addr = listener.local_addr().unwrap();
    let repo: Arc<dyn SceneRepository> = Arc::new(MemoryRepository::new());
    let camera = Box::new(FakeCamera::new(Duration::from_millis(20), 0));
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = rt.spawn(async move {
        serve(listener, &config, camera, repo, async {
            let _ = rx.await;
        })
        .await
    });
    Daemon { addr, stop: Some(tx), rt, task: Some(task) }
}

/// Sends `raw`, reads until the server closes (or 10 s), returns the text.
fn exchange(addr: SocketAddr, raw: &[u8]) -> String {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(raw).unwrap();
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out);
    String::from_utf8_lossy(&out).into_owned()
}

/// The status and JSON error code of the last response in `text`.
fn last_error(text: &str) -> (u16, String) {
    let start = text.rfind("HTTP/1.1 ").unwrap_or_else(|| panic!("no response: {text:?}"));
    let resp = &text[start..];
    let status = resp[9..12].parse().unwrap();
    let (head, body) = resp.split_once("\r\n\r\n").unwrap();
    assert!(head.to_ascii_lowercase().contains("content-type: application/json"), "{head}");
    let v: Value = serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {body:?}"));
    (status, v["error"]["code"].as_str().unwrap().to_string())
}

/// Issue #16 item 10: what the HTTP library would answer with an empty body gets the JSON
/// error shape, also after a good request on the same connection.
#[test]
fn malformed_http_gets_json_errors() {
    let d = daemon("max_uri_bytes = 1024\nmax_request_head_bytes = 4096\nmax_request_headers = 16");
    let cases: Vec<(Vec<u8>, u16, &str)> = vec![
        (b"GARBAGE\r\n\r\n".to_vec(), 400, "bad_request"),
        (b"GET / HTTP/1.1\r\nBad Header: x\r\n\r\n".to_vec(), 400, "bad_request"),
        (b"GET / HTTP/9.9\r\n\r\n".to_vec(), 400, "bad_request"),
        (format!("GET /{} HTTP/1.1\r\n\r\n", "a".repeat(2000)).into_bytes(), 414, "uri_too_long"),
        // Longer than hyper's own limits: still ours.
        (format!("GET /{} HTTP/1.1\r\n\r\n", "a".repeat(100_000)).into_bytes(), 414, "uri_too_long"),
        (
            format!("GET / HTTP/1.1\r\n{}\r\n", (0..40).map(|i| format!("h{i}: v\r\n")).collect::<String>())
                .into_bytes(),
            431,
            "headers_too_large",
        ),
        (format!("GET / HTTP/1.1\r\nx: {}\r\n\r\n", "v".repeat(8000)).into_bytes(), 431, "headers_too_large"),
        (
            b"POST /api/v1/capture HTTP/1.1\r\nContent-Length: 5\r\nTransfer-Encoding: chunked\r\n\r\n"
                .to_vec(),
            400,
            "bad_request",
        ),
    ];
    for (raw, status, code) in cases {
        let text = exchange(d.addr, &raw);
        assert_eq!(
            last_error(&text),
            (status, code.to_string()),
            "{:?}",
            &text[..text.len().min(200)]
        );
    }
    // A good request, then a bad one, pipelined: the answer to the first, then the JSON 400.
    let text = exchange(d.addr, b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n\r\nBAD\r\n\r\n");
    assert!(text.starts_with("HTTP/1.1 200 OK"), "{text}");
    assert!(text.contains("\"status\":\"ok\""), "{text}");
    assert_eq!(last_error(&text), (400, "bad_request".into()));
}

/// Issue #16 item 4: silent and slowloris connections are cut off after the header-read
/// timeout, idle keep-alive ones after the idle timeout.
#[test]
fn silent_partial_and_idle_connections_are_closed_on_time() {
    let d = daemon("header_read_timeout_s = 0.5\nidle_timeout_s = 1.0");
    let t0 = Instant::now();
    // Silent: closed without an answer.
    let silent = exchange(d.addr, b"");
    assert!(silent.is_empty(), "{silent}");
    let took = t0.elapsed();
    assert!(took >= Duration::from_millis(400) && took < Duration::from_secs(5), "{took:?}");
    // Slowloris: a head that never ends gets a JSON 408.
    let mut s = TcpStream::connect(d.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(b"GET /api/v1/health HTTP/1.1\r\nX-a: 1\r\n").unwrap();
    for _ in 0..3 {
        std::thread::sleep(Duration::from_millis(150));
        if s.write_all(b"X-b: 2\r\n").is_err() {
            break;
        }
    }
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out);
    assert_eq!(last_error(&String::from_utf8_lossy(&out)), (408, "header_timeout".into()));
    // Idle after a request: the response, then the close after the idle timeout.
    let mut s = TcpStream::connect(d.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let t1 = Instant::now();
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out);
    let idle = t1.elapsed();
    assert!(String::from_utf8_lossy(&out).starts_with("HTTP/1.1 200"), "{out:?}");
    assert!(idle >= Duration::from_millis(800) && idle < Duration::from_secs(6), "{idle:?}");
    let m = exchange(d.addr, b"GET /metrics HTTP/1.1\r\nConnection: close\r\n\r\n");
    assert!(m.contains("glint_http_connections_timed_out_total"), "{m}");
}

/// Issue #16 item 4: at the connection limit a new connection gets a JSON 503 at once; once
/// the idle ones are cut off, the service answers again.
#[test]
fn the_connection_limit_answers_instead_of_hanging() {
    let d =
        daemon("header_read_timeout_s = 1.0\nmax_connections = 8\nmax_connections_per_client = 8");
    let held: Vec<TcpStream> = (0..8).map(|_| TcpStream::connect(d.addr).unwrap()).collect();
    std::thread::sleep(Duration::from_millis(100));
    let t0 = Instant::now();
    let text = exchange(d.addr, b"GET /api/v1/health HTTP/1.1\r\n\r\n");
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    assert_eq!(last_error(&text), (503, "too_many_connections".into()));
    assert!(text.to_ascii_lowercase().contains("retry-after: 1"), "{text}");
    std::thread::sleep(Duration::from_millis(1500));
    let text = exchange(d.addr, b"GET /api/v1/health HTTP/1.1\r\nConnection: close\r\n\r\n");
    assert!(text.starts_with("HTTP/1.1 200"), "{text}");
    drop(held);
}

/// Issue #16 item 11: a port in use names the key that sets it.
#[test]
fn a_port_in_use_names_server_listen() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let first = rt.block_on(tokio::net::TcpListener::bind("127.0.0.1:0")).unwrap();
    let addr = first.local_addr().unwrap();
    let err = rt.block_on(bind(addr, LISTEN_CONFIG_KEY)).unwrap_err();
    let text = err.to_string();
    assert!(text.contains("server.listen") && text.contains(&addr.to_string()), "{text}");
    assert!(std::error::Error::source(&err).is_some());
}
