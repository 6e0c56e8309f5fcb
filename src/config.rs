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

mod reason;
pub use reason::*;

/// Default listen address: all interfaces, port 8080. The appliance sits on the cell network
/// and robot controllers must reach it, so a configured daemon listens on every interface;
/// mutating routes need the token, reads do not, so bind `server.listen` to the cell
/// interface's address (or firewall the port) where other networks reach the box. Without
/// `--config` (a local try-out) `glint serve` listens on loopback only.
pub const DEFAULT_LISTEN: &str = "0.0.0.0:8080";
/// Default time a request head may take to arrive, seconds (slowloris clients are cut off).
pub const DEFAULT_HEADER_READ_TIMEOUT_S: f64 = 10.0;
/// Default time a connection may sit without a request under way, seconds (also the longest
/// a response write may stall on a client that does not read).
pub const DEFAULT_IDLE_TIMEOUT_S: f64 = 60.0;
/// Default most open connections (the systemd unit's `LimitNOFILE` is far above it).
pub const DEFAULT_MAX_CONNECTIONS: usize = 256;
/// Default most open connections from one client address (a dashboard opens about six).
pub const DEFAULT_MAX_CONNECTIONS_PER_CLIENT: usize = 64;
/// Default largest request head, bytes (431 above).
pub const DEFAULT_MAX_REQUEST_HEAD_BYTES: usize = 16 * 1024;
/// Default most header fields in a request (431 above).
pub const DEFAULT_MAX_REQUEST_HEADERS: usize = 64;
/// Most header fields any config may allow: hyper's own limit (it answers above it itself,
/// without the JSON body).
pub const MAX_REQUEST_HEADERS_LIMIT: usize = 100;
/// Default longest request target, bytes (414 above).
pub const DEFAULT_MAX_URI_BYTES: usize = 8 * 1024;
/// Default bound of the store's final flush at shutdown, seconds (then glint exits and says
/// what it could not flush).
pub const DEFAULT_FLUSH_TIMEOUT_S: f64 = 5.0;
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
/// `POST picks` also waits this long for the camera thread to take the pick (it must be above
/// `capture.frame_timeout_ms`, checked); twice it must stay below `server.request_timeout_s`
/// (checked) so the answer normally comes in time. A pick the camera took is recorded even
/// when its request timed out.
pub const DEFAULT_PICK_FRAME_TIMEOUT_MS: u64 = 10_000;

/// Configuration errors, each naming the offending key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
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
    /// Request-head timeout, seconds.
    pub header_read_timeout_s: Option<f64>,
    /// Idle-connection timeout, seconds.
    pub idle_timeout_s: Option<f64>,
    /// Most open connections.
    pub max_connections: Option<usize>,
    /// Most open connections per client address.
    pub max_connections_per_client: Option<usize>,
    /// Largest request head, bytes.
    pub max_request_head_bytes: Option<usize>,
    /// Most header fields per request.
    pub max_request_headers: Option<usize>,
    /// Longest request target, bytes.
    pub max_uri_bytes: Option<usize>,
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
    /// What the simulated camera watches: `pile` (default) or `sparse`.
    pub sim_layout: Option<crate::sim::cell::CellLayout>,
}

/// `[store]` as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawStore {
    /// Store directory.
    pub path: Option<PathBuf>,
    /// Retention: most scenes kept.
    pub max_scenes: Option<u64>,
    /// Retention: most logical bytes kept.
    pub max_bytes: Option<u64>,
    /// Disk-space reserve, bytes.
    pub min_free_bytes: Option<u64>,
    /// Ballast file, bytes.
    pub ballast_bytes: Option<u64>,
    /// Bound of the final flush at shutdown, seconds.
    pub flush_timeout_s: Option<f64>,
    /// Compression of new frames, `fast` (default) or `balanced`.
    pub frame_compression: Option<crate::store::FrameCompression>,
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
    /// The tote interior in the base frame (issue 15).
    pub bin_box: Option<RawBinBox>,
    /// The gripper cylinder.
    pub gripper: Option<RawGripper>,
    /// Largest rotation σ of a next pick, radians.
    pub max_rotation_sigma_rad: Option<f64>,
    /// Largest translation σ of a next pick, metres.
    pub max_translation_sigma_m: Option<f64>,
    /// Largest tilt of the approach axis from straight down, degrees.
    pub max_approach_tilt_deg: Option<f64>,
    /// Scores within this count as equal (the topmost wins).
    pub score_tie: Option<f64>,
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
    /// `[reason]`.
    #[serde(default)]
    pub reason: RawReason,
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
    /// Longest wait for a request head.
    pub header_read_timeout: Duration,
    /// Longest idle time of a connection (and stall of a write).
    pub idle_timeout: Duration,
    /// Most open connections.
    pub max_connections: usize,
    /// Most open connections per client address.
    pub max_connections_per_client: usize,
    /// Largest request head, bytes.
    pub max_request_head_bytes: usize,
    /// Most header fields per request.
    pub max_request_headers: usize,
    /// Longest request target, bytes.
    pub max_uri_bytes: usize,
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
    /// The simulated camera's cell ([`crate::sim::cell`]); default
    /// [`crate::sim::cell::CellLayout::Pile`].
    pub sim_layout: crate::sim::cell::CellLayout,
}

/// Validated store settings.
#[derive(Debug, Clone, PartialEq)]
pub struct StoreConfig {
    /// Store directory.
    pub path: PathBuf,
    /// Retention by count (`None` = unlimited).
    pub max_scenes: Option<u64>,
    /// Retention by logical bytes (`None` = unlimited).
    pub max_bytes: Option<u64>,
    /// Free space a new scene must leave, bytes.
    pub min_free_bytes: u64,
    /// Ballast released on a full disk, bytes.
    pub ballast_bytes: u64,
    /// Bound of the final flush at shutdown.
    pub flush_timeout: Duration,
    /// Compression of new frames.
    pub frame_compression: crate::store::FrameCompression,
}

impl StoreConfig {
    /// The store's own settings ([`crate::store::StoreConfig`]) for these.
    pub fn store_settings(&self) -> crate::store::StoreConfig {
        crate::store::StoreConfig {
            max_scenes: self.max_scenes,
            max_bytes: self.max_bytes,
            min_free_bytes: self.min_free_bytes,
            ballast_bytes: self.ballast_bytes,
            frame_compression: self.frame_compression,
            ..crate::store::StoreConfig::default()
        }
    }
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
    /// `[reason]`.
    pub reason: ReasonConfig,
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
    bounded(key, value, default, MAX_CAPACITY)
}

fn bounded(
    key: &'static str,
    value: Option<usize>,
    default: usize,
    max: usize,
) -> Result<usize, ConfigError> {
    let n = value.unwrap_or(default);
    if n == 0 || n > max {
        return Err(ConfigError::Invalid { key, problem: format!("{n} is outside 1..={max}") });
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
        let geometry = RawPickGeometry {
            bin_box: self.bin_box,
            gripper: self.gripper,
            max_rotation_sigma_rad: self.max_rotation_sigma_rad,
            max_translation_sigma_m: self.max_translation_sigma_m,
            max_approach_tilt_deg: self.max_approach_tilt_deg,
            score_tie: self.score_tie,
        };
        let mut policy = PickPolicy {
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
            ..PickPolicy::default()
        };
        geometry.apply(&mut policy)?;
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

impl RawStore {
    /// Phase 2 of `[store]`.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the first bad key.
    pub fn validate(self) -> Result<StoreConfig, ConfigError> {
        let path = self.path.unwrap_or_else(|| PathBuf::from(DEFAULT_STORE_PATH));
        if path.as_os_str().is_empty() {
            return Err(ConfigError::Invalid { key: "store.path", problem: "empty".into() });
        }
        if self.max_scenes == Some(0) {
            return Err(ConfigError::Invalid {
                key: "store.max_scenes",
                problem: "0 would keep nothing; leave it out for no limit".into(),
            });
        }
        if self.max_bytes == Some(0) {
            return Err(ConfigError::Invalid {
                key: "store.max_bytes",
                problem: "0 would keep nothing; leave it out for no limit".into(),
            });
        }
        Ok(StoreConfig {
            path,
            max_scenes: self.max_scenes,
            max_bytes: self.max_bytes,
            min_free_bytes: self.min_free_bytes.unwrap_or(crate::store::DEFAULT_MIN_FREE_BYTES),
            ballast_bytes: self.ballast_bytes.unwrap_or(crate::store::DEFAULT_BALLAST_BYTES),
            flush_timeout: seconds(
                "store.flush_timeout_s",
                self.flush_timeout_s,
                DEFAULT_FLUSH_TIMEOUT_S,
            )?,
            frame_compression: self.frame_compression.unwrap_or_default(),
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
            header_read_timeout: seconds(
                "server.header_read_timeout_s",
                s.header_read_timeout_s,
                DEFAULT_HEADER_READ_TIMEOUT_S,
            )?,
            idle_timeout: seconds(
                "server.idle_timeout_s",
                s.idle_timeout_s,
                DEFAULT_IDLE_TIMEOUT_S,
            )?,
            max_connections: bounded(
                "server.max_connections",
                s.max_connections,
                DEFAULT_MAX_CONNECTIONS,
                MAX_CAPACITY,
            )?,
            max_connections_per_client: bounded(
                "server.max_connections_per_client",
                s.max_connections_per_client,
                DEFAULT_MAX_CONNECTIONS_PER_CLIENT,
                MAX_CAPACITY,
            )?,
            max_request_head_bytes: bounded(
                "server.max_request_head_bytes",
                s.max_request_head_bytes,
                DEFAULT_MAX_REQUEST_HEAD_BYTES,
                MAX_BODY_LIMIT_BYTES,
            )?,
            max_request_headers: bounded(
                "server.max_request_headers",
                s.max_request_headers,
                DEFAULT_MAX_REQUEST_HEADERS,
                MAX_REQUEST_HEADERS_LIMIT,
            )?,
            max_uri_bytes: bounded(
                "server.max_uri_bytes",
                s.max_uri_bytes,
                DEFAULT_MAX_URI_BYTES,
                MAX_BODY_LIMIT_BYTES,
            )?,
        };
        if server.max_uri_bytes > server.max_request_head_bytes {
            return Err(ConfigError::Invalid {
                key: "server.max_uri_bytes",
                problem: format!(
                    "{} is above server.max_request_head_bytes ({}), which includes it",
                    server.max_uri_bytes, server.max_request_head_bytes
                ),
            });
        }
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
            sim_layout: c.sim_layout.unwrap_or_default(),
        };
        let store = self.store.validate()?;
        let pick = self.pick.validate()?;
        let reason = self.reason.validate()?;
        if capture.frame_timeout >= pick.frame_timeout {
            return Err(ConfigError::Invalid {
                key: "pick.frame_timeout_ms",
                problem: format!(
                    "{:?} must be above capture.frame_timeout_ms ({:?}): the camera takes a pick \
                     between two frame waits",
                    pick.frame_timeout, capture.frame_timeout
                ),
            });
        }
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
        Ok(Config { server, capture, store, pick, reason })
    }
}

#[cfg(test)]
mod tests;
