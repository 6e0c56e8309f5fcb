//! The daemon's configuration (DESIGN.md §7), parsed in two phases (style rule 8):
//! TOML → [`RawConfig`] (every field optional, unknown keys refused) → [`Config`]
//! (validated, defaults filled in). `systemd/glint.example.toml` lists every key with its
//! default; a test parses it.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;

/// Default listen address: all interfaces, port 8080 (the appliance sits on a cell network).
pub const DEFAULT_LISTEN: &str = "0.0.0.0:8080";
/// Default largest accepted request body, bytes (requests carry small JSON only).
pub const DEFAULT_BODY_LIMIT_BYTES: usize = 64 * 1024;
/// Default per-request timeout, seconds (BOP export of a full-HD scene stays well under it).
pub const DEFAULT_REQUEST_TIMEOUT_S: f64 = 30.0;
/// Default time open connections get to finish after SIGTERM, seconds (below systemd's
/// default 90 s `TimeoutStopSec`).
pub const DEFAULT_DRAIN_TIMEOUT_S: f64 = 10.0;
/// Default capacity of the scene-event broadcast channel (slow SSE clients skip events).
pub const DEFAULT_EVENT_BUFFER: usize = 64;
/// Default wait for one camera frame before the capture loop re-checks for shutdown, ms.
pub const DEFAULT_FRAME_TIMEOUT_MS: u64 = 1000;
/// Default capacity of the camera → pipeline frame queue (the oldest frame is dropped when
/// full).
pub const DEFAULT_FRAME_QUEUE: usize = 4;
/// Default pause between attempts to open a camera that is missing at start-up, ms.
pub const DEFAULT_CAMERA_RETRY_MS: u64 = 2000;
/// Default scene store location (systemd `StateDirectory=glint`).
pub const DEFAULT_STORE_PATH: &str = "/var/lib/glint/store";
/// Shortest accepted bearer token, characters (≥ 128 bits as hex).
pub const MIN_TOKEN_LEN: usize = 32;
/// Largest accepted body limit, bytes (nothing the API takes is near this).
pub const MAX_BODY_LIMIT_BYTES: usize = 16 * 1024 * 1024;
/// Largest accepted timeout of any kind, seconds.
pub const MAX_TIMEOUT_S: f64 = 3600.0;
/// Largest accepted queue or buffer capacity.
pub const MAX_CAPACITY: usize = 4096;

/// Configuration errors, each naming the offending key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The text is not valid TOML for the schema (syntax, type, unknown key).
    #[error("invalid config{}: {message}", origin.as_ref().map(|p| format!(" {}", p.display())).unwrap_or_default())]
    Parse {
        /// The file, when parsing a file.
        origin: Option<PathBuf>,
        /// The TOML parser's message (names line and key).
        message: String,
    },
    /// A value is out of range or missing.
    #[error("config key `{key}`: {problem}")]
    Invalid {
        /// Dotted key, e.g. `server.listen`.
        key: &'static str,
        /// What is wrong.
        problem: String,
    },
}

/// `[server]` as written; every field optional.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawServer {
    /// Listen address `host:port`.
    pub listen: Option<String>,
    /// Bearer token for mutating routes (required).
    pub auth_token: Option<String>,
    /// Largest request body, bytes.
    pub body_limit_bytes: Option<usize>,
    /// Per-request timeout, seconds.
    pub request_timeout_s: Option<f64>,
    /// Drain time after SIGTERM, seconds.
    pub drain_timeout_s: Option<f64>,
    /// Scene-event broadcast capacity.
    pub event_buffer: Option<usize>,
}

/// `[capture]` as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCapture {
    /// Frame wait, ms.
    pub frame_timeout_ms: Option<u64>,
    /// Frame queue capacity.
    pub frame_queue: Option<usize>,
    /// Camera open retry pause, ms.
    pub camera_retry_ms: Option<u64>,
}

/// `[store]` as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawStore {
    /// Store directory.
    pub path: Option<PathBuf>,
}

/// The whole file as written (phase 1).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    /// `[server]`.
    #[serde(default)]
    pub server: RawServer,
    /// `[capture]`.
    #[serde(default)]
    pub capture: RawCapture,
    /// `[store]`.
    #[serde(default)]
    pub store: RawStore,
}

/// Validated HTTP server settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ServerConfig {
    /// Listen address.
    pub listen: SocketAddr,
    /// Bearer token for mutating routes.
    pub auth_token: String,
    /// Largest request body, bytes.
    pub body_limit_bytes: usize,
    /// Per-request timeout.
    pub request_timeout: Duration,
    /// Drain time after SIGTERM.
    pub drain_timeout: Duration,
    /// Scene-event broadcast capacity.
    pub event_buffer: usize,
}

/// Validated capture-loop settings.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureConfig {
    /// Wait for one frame.
    pub frame_timeout: Duration,
    /// Frame queue capacity (≥ 1).
    pub frame_queue: usize,
    /// Camera open retry pause.
    pub camera_retry: Duration,
}

/// Validated store settings.
#[derive(Debug, Clone, PartialEq)]
pub struct StoreConfig {
    /// Store directory.
    pub path: PathBuf,
}

/// The validated configuration (phase 2).
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// `[server]`.
    pub server: ServerConfig,
    /// `[capture]`.
    pub capture: CaptureConfig,
    /// `[store]`.
    pub store: StoreConfig,
}

impl Config {
    /// Parses and validates TOML text.
    ///
    /// # Errors
    /// [`ConfigError::Parse`] for syntax/type/unknown keys, [`ConfigError::Invalid`] for
    /// values out of range.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let raw: RawConfig = toml::from_str(text)
            .map_err(|e| ConfigError::Parse { origin: None, message: e.to_string() })?;
        raw.validate()
    }

    /// Reads, parses and validates a TOML file.
    ///
    /// # Errors
    /// As [`Config::from_toml_str`], plus I/O.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Io { path: path.to_path_buf(), source })?;
        Self::from_toml_str(&text).map_err(|e| match e {
            ConfigError::Parse { message, .. } => {
                ConfigError::Parse { origin: Some(path.to_path_buf()), message }
            }
            other => other,
        })
    }
}

fn seconds(key: &'static str, value: Option<f64>, default: f64) -> Result<Duration, ConfigError> {
    let s = value.unwrap_or(default);
    if !s.is_finite() || s <= 0.0 || s > MAX_TIMEOUT_S {
        return Err(ConfigError::Invalid {
            key,
            problem: format!("{s} s is outside (0, {MAX_TIMEOUT_S}]"),
        });
    }
    Ok(Duration::from_secs_f64(s))
}

fn millis(key: &'static str, value: Option<u64>, default: u64) -> Result<Duration, ConfigError> {
    let ms = value.unwrap_or(default);
    if ms == 0 || ms as f64 / 1000.0 > MAX_TIMEOUT_S {
        return Err(ConfigError::Invalid {
            key,
            problem: format!("{ms} ms is outside (0, {MAX_TIMEOUT_S} s]"),
        });
    }
    Ok(Duration::from_millis(ms))
}

fn capacity(key: &'static str, value: Option<usize>, default: usize) -> Result<usize, ConfigError> {
    let n = value.unwrap_or(default);
    if n == 0 || n > MAX_CAPACITY {
        return Err(ConfigError::Invalid {
            key,
            problem: format!("{n} is outside 1..={MAX_CAPACITY}"),
        });
    }
    Ok(n)
}

impl RawConfig {
    /// Phase 2: fills defaults and checks every value.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the first bad key.
    pub fn validate(self) -> Result<Config, ConfigError> {
        let s = self.server;
        let listen_text = s.listen.unwrap_or_else(|| DEFAULT_LISTEN.to_string());
        let listen: SocketAddr = listen_text.parse().map_err(|_| ConfigError::Invalid {
            key: "server.listen",
            problem: format!("`{listen_text}` is not an address like 0.0.0.0:8080"),
        })?;
        let auth_token = s.auth_token.ok_or(ConfigError::Invalid {
            key: "server.auth_token",
            problem: "missing (mutating routes need a bearer token)".into(),
        })?;
        if auth_token.len() < MIN_TOKEN_LEN || !auth_token.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(ConfigError::Invalid {
                key: "server.auth_token",
                problem: format!(
                    "must be at least {MIN_TOKEN_LEN} printable ASCII characters without spaces"
                ),
            });
        }
        let body_limit_bytes = s.body_limit_bytes.unwrap_or(DEFAULT_BODY_LIMIT_BYTES);
        if body_limit_bytes == 0 || body_limit_bytes > MAX_BODY_LIMIT_BYTES {
            return Err(ConfigError::Invalid {
                key: "server.body_limit_bytes",
                problem: format!("{body_limit_bytes} is outside 1..={MAX_BODY_LIMIT_BYTES}"),
            });
        }
        let server = ServerConfig {
            listen,
            auth_token,
            body_limit_bytes,
            request_timeout: seconds(
                "server.request_timeout_s",
                s.request_timeout_s,
                DEFAULT_REQUEST_TIMEOUT_S,
            )?,
            drain_timeout: seconds(
                "server.drain_timeout_s",
                s.drain_timeout_s,
                DEFAULT_DRAIN_TIMEOUT_S,
            )?,
            event_buffer: capacity("server.event_buffer", s.event_buffer, DEFAULT_EVENT_BUFFER)?,
        };
        let c = self.capture;
        let capture = CaptureConfig {
            frame_timeout: millis(
                "capture.frame_timeout_ms",
                c.frame_timeout_ms,
                DEFAULT_FRAME_TIMEOUT_MS,
            )?,
            frame_queue: capacity("capture.frame_queue", c.frame_queue, DEFAULT_FRAME_QUEUE)?,
            camera_retry: millis(
                "capture.camera_retry_ms",
                c.camera_retry_ms,
                DEFAULT_CAMERA_RETRY_MS,
            )?,
        };
        let path = self.store.path.unwrap_or_else(|| PathBuf::from(DEFAULT_STORE_PATH));
        if path.as_os_str().is_empty() {
            return Err(ConfigError::Invalid { key: "store.path", problem: "empty".into() });
        }
        Ok(Config { server, capture, store: StoreConfig { path } })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOKEN: &str = "0123456789abcdef0123456789abcdef";

    #[test]
    fn defaults_fill_in() {
        let c = Config::from_toml_str(&format!("[server]\nauth_token = \"{TOKEN}\"\n")).unwrap();
        assert_eq!(c.server.listen, DEFAULT_LISTEN.parse().unwrap());
        assert_eq!(c.server.body_limit_bytes, DEFAULT_BODY_LIMIT_BYTES);
        assert_eq!(c.capture.frame_queue, DEFAULT_FRAME_QUEUE);
        assert_eq!(c.store.path, PathBuf::from(DEFAULT_STORE_PATH));
    }

    #[test]
    fn bad_values_name_their_key() {
        let cases = [
            ("", "server.auth_token"),
            ("[server]\nauth_token = \"short\"", "server.auth_token"),
            (
                &format!("[server]\nauth_token = \"{TOKEN}\"\nlisten = \"nope\"") as &str,
                "server.listen",
            ),
            (
                &format!("[server]\nauth_token = \"{TOKEN}\"\ndrain_timeout_s = -1.0"),
                "server.drain_timeout_s",
            ),
            (
                &format!("[server]\nauth_token = \"{TOKEN}\"\n[capture]\nframe_queue = 0"),
                "capture.frame_queue",
            ),
        ];
        for (text, key) in cases {
            match Config::from_toml_str(text) {
                Err(ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
    }

    #[test]
    fn unknown_keys_and_types_are_parse_errors() {
        let e = Config::from_toml_str(&format!("[server]\nauth_token = \"{TOKEN}\"\nlsten = 1"));
        assert!(matches!(e, Err(ConfigError::Parse { .. })), "{e:?}");
        let e = Config::from_toml_str(&format!(
            "[server]\nauth_token = \"{TOKEN}\"\nevent_buffer = \"x\""
        ));
        assert!(matches!(e, Err(ConfigError::Parse { .. })), "{e:?}");
    }
}
