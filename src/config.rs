//! The daemon's configuration (DESIGN.md §7), parsed in two phases (style rule 8):
//! TOML → [`RawConfig`] (every field optional, unknown keys refused) → [`Config`]
//! (validated, defaults filled in). `systemd/glint.example.toml` lists every key with its
//! default; a test parses it.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::camera::pick::DEFAULT_PICK_TOLERANCE_M;
use crate::picking::PickPolicy;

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

/// The placeholder `systemd/glint.example.toml` ships as `server.auth_token`; refused.
pub const EXAMPLE_TOKEN_PLACEHOLDER: &str = "REPLACE-WITH-openssl-rand-hex-32-OUTPUT";
/// Words that mark a token as a placeholder copied from documentation (case-insensitive).
pub const PLACEHOLDER_TOKEN_WORDS: &[&str] =
    &["replace", "changeme", "change-me", "placeholder", "example", "openssl", "xxxxxxxx"];
/// Fewest distinct characters a token needs (a hex token of 32 random characters has ~14).
pub const MIN_TOKEN_DISTINCT_CHARS: usize = 8;
/// How to make a good token, quoted in the error.
pub const TOKEN_HOWTO: &str = "generate one with `openssl rand -hex 32` (or `head -c 32 \
/dev/urandom | xxd -p -c 64`) and put it in server.auth_token";
/// Largest accepted |translation| of the hand-eye transform `base_T_cam`, metres (a value in
/// millimetres would exceed it).
pub const MAX_HAND_EYE_DISTANCE_M: f64 = 10.0;
/// Largest accepted |translation| of a grasp offset from the object origin, metres.
pub const MAX_GRASP_OFFSET_M: f64 = 1.0;
/// Largest deviation of `R·Rᵀ` from the identity (and of `det R` from 1) accepted for a
/// configured rotation (row-major 3×3; 6 printed decimals are enough).
pub const ROTATION_ORTHONORMAL_TOL: f64 = 1e-5;
pub use crate::picking::{
    DEFAULT_APPROACH_DISTANCE_M, DEFAULT_MIN_PICK_SCORE, DEFAULT_MIN_VISIBLE_FRACTION,
};
/// Default wait for the first frame after a pick, ms (a sim re-settle and render included).
/// `POST picks` waits twice this for the camera thread, which must stay below
/// `server.request_timeout_s` (checked), or a pick could be acted out but not recorded.
pub const DEFAULT_PICK_FRAME_TIMEOUT_MS: u64 = 10_000;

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

/// A rigid transform as written: rotation row-major 3×3 and translation in metres; each
/// defaults to the identity.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTransform {
    /// Rotation, row-major 3×3.
    pub r: Option<[f64; 9]>,
    /// Translation, metres.
    pub t_m: Option<[f64; 3]>,
}

/// One `[[pick.part]]` grasp override as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPartGrasp {
    /// BOP object id.
    pub obj_id: u32,
    /// `obj_T_grasp` of this part.
    pub obj_t_grasp: RawTransform,
}

/// `[pick]` as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPick {
    /// Hand-eye calibration: the camera's pose in the robot base frame.
    pub base_t_cam: Option<RawTransform>,
    /// Grasp pose in the object frame for parts without an override.
    pub obj_t_grasp: Option<RawTransform>,
    /// Per-part grasp overrides.
    #[serde(default)]
    pub part: Vec<RawPartGrasp>,
    /// Pre-pick distance behind the grasp, metres.
    pub approach_distance_m: Option<f64>,
    /// Lowest score of a next pick.
    pub min_score: Option<f64>,
    /// Lowest visible fraction of a next pick.
    pub min_visible_fraction: Option<f64>,
    /// Pick-report matching tolerance, metres.
    pub match_tolerance_m: Option<f64>,
    /// Wait for the frame after a pick, ms.
    pub frame_timeout_ms: Option<u64>,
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
    /// `[pick]`.
    #[serde(default)]
    pub pick: RawPick,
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

/// Validated pick settings (DESIGN.md §7 "next pick … via a configured hand-eye transform,
/// grasp point from the part's pick points, pre-pick approach"): the pick policy and the
/// camera side of a pick.
#[derive(Debug, Clone, PartialEq)]
pub struct PickConfig {
    /// Hand-eye transform, grasp offsets, approach and the next-pick rule (`base_t_cam`,
    /// `obj_t_grasp`, `[[pick.part]]`, `approach_distance_m`, `min_score`,
    /// `min_visible_fraction`).
    pub policy: PickPolicy,
    /// Largest distance between a reported pick position and a simulated instance, metres.
    pub match_tolerance_m: f64,
    /// Wait for the first frame after a pick.
    pub frame_timeout: Duration,
}

impl Default for PickConfig {
    fn default() -> Self {
        Self {
            policy: PickPolicy::default(),
            match_tolerance_m: DEFAULT_PICK_TOLERANCE_M,
            frame_timeout: Duration::from_millis(DEFAULT_PICK_FRAME_TIMEOUT_MS),
        }
    }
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
    /// `[pick]`.
    pub pick: PickConfig,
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

/// Checks a bearer token: long enough, printable, not a documentation placeholder, not a
/// trivially guessable pattern (few distinct characters, a short unit repeated).
///
/// # Errors
/// [`ConfigError::Invalid`] on `server.auth_token`, saying how to generate a good one.
pub fn check_token(token: &str) -> Result<(), ConfigError> {
    let invalid = |problem: String| ConfigError::Invalid {
        key: "server.auth_token",
        problem: format!("{problem}; {TOKEN_HOWTO}"),
    };
    let lower = token.to_ascii_lowercase();
    if token == EXAMPLE_TOKEN_PLACEHOLDER
        || PLACEHOLDER_TOKEN_WORDS.iter().any(|w| lower.contains(w))
    {
        return Err(invalid("is the example config's placeholder, not a secret".into()));
    }
    if token.len() < MIN_TOKEN_LEN || !token.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(invalid(format!(
            "must be at least {MIN_TOKEN_LEN} printable ASCII characters without spaces"
        )));
    }
    let distinct = token.bytes().collect::<std::collections::BTreeSet<u8>>().len();
    let bytes = token.as_bytes();
    let repeated = (1..=bytes.len() / 2)
        .any(|p| bytes.len().is_multiple_of(p) && bytes.chunks(p).all(|c| c == &bytes[..p]));
    if distinct < MIN_TOKEN_DISTINCT_CHARS || repeated {
        return Err(invalid(format!(
            "is too weak (a repeated pattern or fewer than {MIN_TOKEN_DISTINCT_CHARS} distinct \
             characters)"
        )));
    }
    Ok(())
}

fn transform(
    key: &'static str,
    raw: Option<&RawTransform>,
    max_t_m: f64,
) -> Result<Isometry3<f64>, ConfigError> {
    let invalid = |problem: String| ConfigError::Invalid { key, problem };
    let r = raw.and_then(|t| t.r).unwrap_or([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    let t = raw.and_then(|t| t.t_m).unwrap_or([0.0; 3]);
    if !r.iter().chain(&t).all(|v| v.is_finite()) {
        return Err(invalid("rotation and translation must be finite".into()));
    }
    let m = Matrix3::from_row_slice(&r);
    let err = (m * m.transpose() - Matrix3::identity()).abs().max();
    let det = m.determinant();
    if err > ROTATION_ORTHONORMAL_TOL || (det - 1.0).abs() > ROTATION_ORTHONORMAL_TOL {
        return Err(invalid(format!(
            "rotation `r` (row-major) is not a proper rotation: |R·Rᵀ − I| = {err:.2e}, \
             det = {det:.6}"
        )));
    }
    let tv = Vector3::from(t);
    if tv.norm() > max_t_m {
        return Err(invalid(format!(
            "translation `t_m` is {:.3} m long, above {max_t_m} m (metres, not millimetres)",
            tv.norm()
        )));
    }
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    Ok(Isometry3::from_parts(Translation3::from(tv), q))
}

fn fraction(key: &'static str, value: Option<f64>, default: f64) -> Result<f64, ConfigError> {
    let v = value.unwrap_or(default);
    if !(0.0..=1.0).contains(&v) {
        return Err(ConfigError::Invalid { key, problem: format!("{v} is outside [0, 1]") });
    }
    Ok(v)
}

fn metres(key: &'static str, value: Option<f64>, default: f64) -> Result<f64, ConfigError> {
    let v = value.unwrap_or(default);
    if !(v.is_finite() && v > 0.0 && v <= MAX_GRASP_OFFSET_M) {
        return Err(ConfigError::Invalid {
            key,
            problem: format!("{v} m is outside (0, {MAX_GRASP_OFFSET_M}] m"),
        });
    }
    Ok(v)
}

impl RawPick {
    /// Phase 2 of `[pick]`.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the first bad key.
    pub fn validate(self) -> Result<PickConfig, ConfigError> {
        let d = PickConfig::default();
        let dp = &d.policy;
        let mut by_obj = Vec::with_capacity(self.part.len());
        for p in &self.part {
            if by_obj.iter().any(|(id, _)| *id == p.obj_id) {
                return Err(ConfigError::Invalid {
                    key: "pick.part.obj_id",
                    problem: format!("object {} has two grasp overrides", p.obj_id),
                });
            }
            let t = transform("pick.part.obj_t_grasp", Some(&p.obj_t_grasp), MAX_GRASP_OFFSET_M)?;
            by_obj.push((p.obj_id, t));
        }
        let policy = PickPolicy {
            base_t_cam: transform(
                "pick.base_t_cam",
                self.base_t_cam.as_ref(),
                MAX_HAND_EYE_DISTANCE_M,
            )?,
            default_obj_t_grasp: transform(
                "pick.obj_t_grasp",
                self.obj_t_grasp.as_ref(),
                MAX_GRASP_OFFSET_M,
            )?,
            obj_t_grasp_by_obj: by_obj,
            approach_distance_m: metres(
                "pick.approach_distance_m",
                self.approach_distance_m,
                dp.approach_distance_m,
            )?,
            min_score: fraction("pick.min_score", self.min_score, dp.min_score)?,
            min_visible_fraction: fraction(
                "pick.min_visible_fraction",
                self.min_visible_fraction,
                dp.min_visible_fraction,
            )?,
        };
        Ok(PickConfig {
            policy,
            match_tolerance_m: metres(
                "pick.match_tolerance_m",
                self.match_tolerance_m,
                d.match_tolerance_m,
            )?,
            frame_timeout: millis(
                "pick.frame_timeout_ms",
                self.frame_timeout_ms,
                DEFAULT_PICK_FRAME_TIMEOUT_MS,
            )?,
        })
    }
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
        check_token(&auth_token)?;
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
        let pick = self.pick.validate()?;
        if pick.frame_timeout * 2 >= server.request_timeout {
            return Err(ConfigError::Invalid {
                key: "pick.frame_timeout_ms",
                problem: format!(
                    "twice it ({:?}) must stay below server.request_timeout_s ({:?}): a pick \
                     answered after the request timed out would go unrecorded",
                    pick.frame_timeout * 2,
                    server.request_timeout
                ),
            });
        }
        Ok(Config { server, capture, store: StoreConfig { path }, pick })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOKEN: &str = "9f2c4e7a1b8d3f60c5a2e9b47d1f0c8e";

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
    fn placeholder_and_weak_tokens_are_refused() {
        for bad in [
            EXAMPLE_TOKEN_PLACEHOLDER,
            "please-replace-me-with-a-secret-value-0123",
            "00000000000000000000000000000000",
            "0123456789abcdef0123456789abcdef",
            "abababababababababababababababab",
            "short",
        ] {
            match check_token(bad) {
                Err(ConfigError::Invalid { key: "server.auth_token", problem }) => {
                    assert!(problem.contains("openssl rand -hex 32"), "{problem}");
                }
                other => panic!("{bad}: {other:?}"),
            }
        }
        check_token(TOKEN).unwrap();
    }

    #[test]
    fn pick_transforms_are_validated() {
        let base = format!("[server]\nauth_token = \"{TOKEN}\"\n");
        let c = Config::from_toml_str(&base).unwrap();
        assert_eq!(c.pick.policy.base_t_cam, Isometry3::identity());
        assert_eq!(c.pick.policy.obj_t_grasp(7), Isometry3::identity());
        let ok = format!(
            "{base}[pick]\nbase_t_cam = {{ r = [0, -1, 0, 1, 0, 0, 0, 0, 1], t_m = [0.5, 0, 0.8] }}\n\
             [[pick.part]]\nobj_id = 3\nobj_t_grasp = {{ t_m = [0, 0, 0.01] }}\n"
        );
        let c = Config::from_toml_str(&ok).unwrap();
        let p = c.pick.policy.base_t_cam * nalgebra::Point3::new(1.0, 0.0, 0.0);
        assert!((p - nalgebra::Point3::new(0.5, 1.0, 0.8)).norm() < 1e-12, "{p}");
        assert_eq!(c.pick.policy.obj_t_grasp(3).translation.vector.z, 0.01);
        for (pick, key) in [
            ("base_t_cam = { r = [1, 0, 0, 0, 2, 0, 0, 0, 1] }", "pick.base_t_cam"),
            ("base_t_cam = { r = [-1, 0, 0, 0, 1, 0, 0, 0, 1] }", "pick.base_t_cam"),
            ("base_t_cam = { t_m = [500.0, 0, 800.0] }", "pick.base_t_cam"),
            ("base_t_cam = { t_m = [nan, 0, 0] }", "pick.base_t_cam"),
            ("obj_t_grasp = { t_m = [0, 0, 2.0] }", "pick.obj_t_grasp"),
            ("min_score = 1.5", "pick.min_score"),
            ("approach_distance_m = 0.0", "pick.approach_distance_m"),
            ("frame_timeout_ms = 15000", "pick.frame_timeout_ms"),
        ] {
            match Config::from_toml_str(&format!("{base}[pick]\n{pick}\n")) {
                Err(ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key, "{pick}"),
                other => panic!("{pick}: {other:?}"),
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
