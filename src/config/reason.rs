//! `[reason]`: the daemon's reasoning worker (issue 15 item 2) and `[pick]`'s pick-geometry
//! keys (bin box, gripper, uncertainty and tilt limits; item 3). Defaults are documented on
//! each constant; `systemd/glint.example.toml` lists them.

use std::path::PathBuf;

use serde::Deserialize;

use super::{bounded, fraction, ConfigError};
use crate::linemod::templates::TemplateSetParams;
use crate::metric::RuntimeOptions;
use crate::mopr::MoprParams;
use crate::picking::{BinBox, Gripper, PickPolicy};
use crate::segment::model::{DEFAULT_SEGMENT_MODEL, DEFAULT_SEGMENT_THREADS};
use crate::segment::SegmentRuntime;

/// Default: reason about every captured scene.
pub const DEFAULT_REASON_ENABLED: bool = true;
/// Default: a scene captured right after a pick is reasoned incrementally from the previous
/// scene's result (DESIGN §5.5; the change detection falls back to a full run when unsure).
pub const DEFAULT_REASON_INCREMENTAL: bool = true;
/// Default scenes waiting for the worker (a full queue drops the oldest waiting scene).
pub const DEFAULT_REASON_QUEUE: usize = 1;
/// Most scenes that may wait: the newest scene is what a robot asks about, older ones only
/// delay it.
pub const MAX_REASON_QUEUE: usize = 2;
/// Largest template subdivision level accepted (3 = 642 views).
pub const MAX_TEMPLATE_SUBDIVISIONS: u32 = 3;
/// Largest number of MoPR iterations / samples accepted in any loop.
pub const MAX_REASON_ITERATIONS: usize = 1000;
/// Largest template distance accepted, metres.
pub const MAX_TEMPLATE_DISTANCE_M: f64 = 5.0;
/// Where an installed appliance keeps the shipped segmenter (the systemd unit's layout).
pub const INSTALLED_SEGMENT_MODEL: &str = "/usr/share/glint/models/segment/segment_fp32.onnx";

/// Largest bin-box coordinate accepted, metres (millimetre values would exceed it).
pub const MAX_BIN_COORD_M: f64 = 10.0;
/// Largest gripper dimension accepted, metres.
pub const MAX_GRIPPER_M: f64 = 1.0;

/// `[reason]` as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawReason {
    /// Reason about captured scenes.
    pub enabled: Option<bool>,
    /// Scenes that may wait for the worker (1–2).
    pub queue: Option<usize>,
    /// Template icosahedron subdivision level.
    pub template_subdivisions: Option<u32>,
    /// Template in-plane step, degrees.
    pub template_in_plane_step_deg: Option<f64>,
    /// Template camera distances, metres.
    pub template_distances_m: Option<Vec<f64>>,
    /// Template cache folder.
    pub template_cache_dir: Option<PathBuf>,
    /// MoPR outer iterations N.
    pub outer_iterations: Option<usize>,
    /// MoPR CEM iterations M.
    pub cem_iterations: Option<usize>,
    /// MoPR samples per CEM iteration (also the LINE-2D hypothesis pool's floor).
    pub samples: Option<usize>,
    /// Seed of MoPR's sampling.
    pub seed: Option<u64>,
    /// The perceptual metric model (ONNX) that votes among MoPR's candidates.
    pub metric_model: Option<PathBuf>,
    /// The ONNX Runtime library for the metric (else `ORT_DYLIB_PATH`).
    pub metric_ort_library: Option<PathBuf>,
    /// Intra-op threads of the metric's session.
    pub metric_threads: Option<usize>,
    /// Incremental MoPR after a pick.
    pub incremental: Option<bool>,
    /// Where the instance masks come from ([`MaskMode`]).
    pub masks: Option<MaskMode>,
    /// The learned segmenter (ONNX).
    pub segment_model: Option<PathBuf>,
    /// The ONNX Runtime library for the segmenter (else `metric_ort_library`, else
    /// `ORT_DYLIB_PATH`).
    pub segment_ort_library: Option<PathBuf>,
    /// Intra-op threads of the segmenter's session.
    pub segment_threads: Option<usize>,
    /// How the reasoning threads give way to the API ([`ReasoningPriority`]).
    pub priority: Option<ReasoningPriority>,
}

/// `[reason] priority`: how the reasoning threads give the CPUs to request handlers, capture
/// and the camera (issue 15 item 9; `server::priority`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ReasoningPriority {
    /// Linux `SCHED_IDLE`: reasoning runs only on a CPU nothing else wants, and a request
    /// handler that wakes up preempts it at once. The default. Other work that keeps every
    /// CPU busy (not the appliance's case) would stall reasoning.
    Idle,
    /// nice +10 under the normal scheduler: a tenth of a CPU's share against a handler that
    /// wants it, but a waking handler may wait for the kernel's wake-up granularity (the
    /// policy before `idle`).
    Nice,
}

/// Default [`ReasoningPriority`].
pub const DEFAULT_REASONING_PRIORITY: ReasoningPriority = ReasoningPriority::Idle;

/// `[reason] masks`: where the instance masks MoPR starts from come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MaskMode {
    /// The camera's own masks where it gives them (the sim camera's degraded masks), else
    /// the learned segmenter (every RealSense and replay frame). The default.
    Auto,
    /// Only the camera's masks: a frame without them is not reasoned about.
    Camera,
    /// The learned segmenter on every frame, also the sim camera's.
    Model,
    /// The classical segmenter (no learning) on every frame.
    Classical,
}

/// Default [`MaskMode`].
pub const DEFAULT_MASK_MODE: MaskMode = MaskMode::Auto;

/// `[reason] masks` and `segment_*`: the instance masks of the frames.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SegmentConfig {
    /// Where they come from; default [`DEFAULT_MASK_MODE`].
    pub mode: MaskMode,
    /// The learned segmenter's model; default [`default_segment_model`].
    pub model: PathBuf,
    /// Its session: `segment_ort_library` (default `metric_ort_library`, else
    /// `ORT_DYLIB_PATH`), `segment_threads` (default [`DEFAULT_SEGMENT_THREADS`]).
    pub runtime: SegmentRuntime,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        Self {
            mode: DEFAULT_MASK_MODE,
            model: default_segment_model(),
            runtime: SegmentRuntime::default(),
        }
    }
}

/// The shipped segmenter: `models/segment/segment_fp32.onnx` under the working folder, else
/// under the source tree this binary was built from, else the installed
/// [`INSTALLED_SEGMENT_MODEL`] (whether or not it exists: loading it names the path).
pub fn default_segment_model() -> PathBuf {
    let local = PathBuf::from(DEFAULT_SEGMENT_MODEL);
    if local.is_file() {
        return local;
    }
    let built = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_SEGMENT_MODEL);
    if built.is_file() {
        return built;
    }
    PathBuf::from(INSTALLED_SEGMENT_MODEL)
}

/// Validated `[reason]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ReasonConfig {
    /// Whether captured scenes are reasoned about; default [`DEFAULT_REASON_ENABLED`].
    pub enabled: bool,
    /// Scenes that may wait; default [`DEFAULT_REASON_QUEUE`], at most [`MAX_REASON_QUEUE`].
    pub queue: usize,
    /// Templates of the camera's part (the camera's intrinsics are filled in at start-up);
    /// default [`TemplateSetParams::default`].
    pub templates: TemplateSetParams,
    /// Whether `template_distances_m` was given; when not, the daemon fits the distances to
    /// the camera's working range where it knows one (the sim camera's cell).
    pub template_distances_configured: bool,
    /// Template cache; default `$XDG_CACHE_HOME/glint/templates` (else
    /// `~/.cache/glint/templates`).
    pub template_cache_dir: PathBuf,
    /// MoPR; default [`MoprParams::default`] (N, M, samples and seed configurable).
    pub mopr: MoprParams,
    /// Reason a scene captured right after a pick incrementally from the previous scene's
    /// result ([`crate::mopr::incremental`], default thresholds); default
    /// [`DEFAULT_REASON_INCREMENTAL`].
    pub incremental: bool,
    /// The instance masks of the frames (issue #17).
    pub segment: SegmentConfig,
    /// The perceptual metric (paper §III-C): when set, each object's final pose is its
    /// candidates' sliding-window vote winner instead of the best Ẽ. Default: none (a model
    /// needs the ONNX Runtime library, which the appliance image may lack; a configured one
    /// that cannot be loaded disables reasoning with the error in `/status`, never silently).
    pub metric: Option<MetricConfig>,
    /// How the reasoning threads give way; default [`DEFAULT_REASONING_PRIORITY`].
    pub priority: ReasoningPriority,
}

/// `[reason] metric_*`: the voting metric.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MetricConfig {
    /// The model file (fp32 or int8 ONNX, `models/metric/`).
    pub model: PathBuf,
    /// Session options: `metric_ort_library` (default `ORT_DYLIB_PATH`), `metric_threads`
    /// (default [`crate::metric::model::DEFAULT_THREADS`]).
    pub runtime: RuntimeOptions,
}

impl Default for ReasonConfig {
    fn default() -> Self {
        Self {
            enabled: DEFAULT_REASON_ENABLED,
            queue: DEFAULT_REASON_QUEUE,
            templates: TemplateSetParams::default(),
            template_distances_configured: false,
            template_cache_dir: user_cache_dir().join("templates"),
            mopr: MoprParams::default(),
            incremental: DEFAULT_REASON_INCREMENTAL,
            segment: SegmentConfig::default(),
            metric: None,
            priority: DEFAULT_REASONING_PRIORITY,
        }
    }
}

/// The user cache folder of glint (`$XDG_CACHE_HOME/glint`, else `~/.cache/glint`).
pub fn user_cache_dir() -> PathBuf {
    std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(|| PathBuf::from(".cache"))
        .join("glint")
}

fn iterations(key: &'static str, v: Option<usize>, default: usize) -> Result<usize, ConfigError> {
    let n = bounded(key, v, default, MAX_REASON_ITERATIONS)?;
    if n == 0 {
        return Err(ConfigError::Invalid { key, problem: "must be at least 1".into() });
    }
    Ok(n)
}

impl RawReason {
    /// Phase 2 of `[reason]`.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the first bad key.
    pub fn validate(self) -> Result<ReasonConfig, ConfigError> {
        let d = ReasonConfig::default();
        let queue = bounded("reason.queue", self.queue, d.queue, MAX_REASON_QUEUE)?;
        if queue == 0 {
            return Err(ConfigError::Invalid {
                key: "reason.queue",
                problem: "must be 1 or 2 (a full queue drops the oldest waiting scene)".into(),
            });
        }
        let mut templates = d.templates.clone();
        if let Some(s) = self.template_subdivisions {
            if s > MAX_TEMPLATE_SUBDIVISIONS {
                return Err(ConfigError::Invalid {
                    key: "reason.template_subdivisions",
                    problem: format!("{s} is above {MAX_TEMPLATE_SUBDIVISIONS}"),
                });
            }
            templates.subdivisions = s;
        }
        if let Some(deg) = self.template_in_plane_step_deg {
            if !(deg.is_finite() && deg > 0.0 && deg <= 360.0) {
                return Err(ConfigError::Invalid {
                    key: "reason.template_in_plane_step_deg",
                    problem: format!("{deg}° is outside (0, 360]"),
                });
            }
            templates.in_plane_step_rad = deg.to_radians();
        }
        let template_distances_configured = self.template_distances_m.is_some();
        if let Some(ds) = self.template_distances_m {
            if ds.is_empty()
                || ds.iter().any(|z| !(z.is_finite() && *z > 0.0 && *z <= MAX_TEMPLATE_DISTANCE_M))
            {
                return Err(ConfigError::Invalid {
                    key: "reason.template_distances_m",
                    problem: format!(
                        "{ds:?}: give one or more distances in (0, {MAX_TEMPLATE_DISTANCE_M}] m"
                    ),
                });
            }
            templates.distances_m = ds;
        }
        let mut mopr = d.mopr.clone();
        mopr.outer_iterations =
            iterations("reason.outer_iterations", self.outer_iterations, mopr.outer_iterations)?;
        mopr.cem_iterations =
            iterations("reason.cem_iterations", self.cem_iterations, mopr.cem_iterations)?;
        mopr.samples = iterations("reason.samples", self.samples, mopr.samples)?;
        mopr.hypothesis_pool = mopr.hypothesis_pool.max(mopr.samples);
        if self.samples.is_some() {
            // A smaller sample budget also draws a smaller LINE-2D pool (as `glint reason`).
            mopr.hypothesis_pool = mopr.samples;
        }
        mopr.seed = self.seed.unwrap_or(mopr.seed);
        let segment = SegmentConfig {
            mode: self.masks.unwrap_or(DEFAULT_MASK_MODE),
            model: self.segment_model.unwrap_or(d.segment.model),
            runtime: SegmentRuntime {
                library: self.segment_ort_library.or_else(|| self.metric_ort_library.clone()),
                threads: iterations(
                    "reason.segment_threads",
                    self.segment_threads,
                    DEFAULT_SEGMENT_THREADS,
                )?,
            },
        };
        let metric = match self.metric_model {
            Some(model) => {
                let mut runtime = RuntimeOptions {
                    library: self.metric_ort_library,
                    ..RuntimeOptions::default()
                };
                runtime.threads =
                    iterations("reason.metric_threads", self.metric_threads, runtime.threads)?;
                Some(MetricConfig { model, runtime })
            }
            None if self.metric_ort_library.is_some() || self.metric_threads.is_some() => {
                return Err(ConfigError::Invalid {
                    key: "reason.metric_model",
                    problem: "metric_ort_library / metric_threads are set but no metric_model"
                        .into(),
                });
            }
            None => None,
        };
        Ok(ReasonConfig {
            enabled: self.enabled.unwrap_or(d.enabled),
            queue,
            templates,
            template_distances_configured,
            template_cache_dir: self.template_cache_dir.unwrap_or(d.template_cache_dir),
            mopr,
            incremental: self.incremental.unwrap_or(d.incremental),
            segment,
            metric,
            priority: self.priority.unwrap_or(d.priority),
        })
    }
}

/// `[pick.bin_box]` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBinBox {
    /// Lower corner, base frame, metres.
    pub min_m: [f64; 3],
    /// Upper corner (z: the rim), base frame, metres.
    pub max_m: [f64; 3],
}

/// `[pick.gripper]` as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGripper {
    /// Cylinder radius, metres.
    pub radius_m: Option<f64>,
    /// Cylinder length behind the grasp, metres.
    pub length_m: Option<f64>,
}

/// The pick-geometry keys of `[pick]` as written.
#[derive(Debug, Clone, Default)]
pub struct RawPickGeometry {
    /// `pick.bin_box`.
    pub bin_box: Option<RawBinBox>,
    /// `pick.gripper`.
    pub gripper: Option<RawGripper>,
    /// `pick.max_rotation_sigma_rad`.
    pub max_rotation_sigma_rad: Option<f64>,
    /// `pick.max_translation_sigma_m`.
    pub max_translation_sigma_m: Option<f64>,
    /// `pick.max_approach_tilt_deg`.
    pub max_approach_tilt_deg: Option<f64>,
    /// `pick.score_tie`.
    pub score_tie: Option<f64>,
}

fn positive(key: &'static str, v: Option<f64>, default: f64, max: f64) -> Result<f64, ConfigError> {
    let x = v.unwrap_or(default);
    if !(x.is_finite() && x > 0.0 && x <= max) {
        return Err(ConfigError::Invalid { key, problem: format!("{x} is outside (0, {max}]") });
    }
    Ok(x)
}

impl RawPickGeometry {
    /// Phase 2: fills the geometry fields of `policy`.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the first bad key.
    pub fn apply(self, policy: &mut PickPolicy) -> Result<(), ConfigError> {
        if let Some(b) = self.bin_box {
            let ok = (0..3).all(|k| {
                b.min_m[k].is_finite()
                    && b.max_m[k].is_finite()
                    && b.min_m[k] < b.max_m[k]
                    && b.min_m[k].abs() <= MAX_BIN_COORD_M
                    && b.max_m[k].abs() <= MAX_BIN_COORD_M
            });
            if !ok {
                return Err(ConfigError::Invalid {
                    key: "pick.bin_box",
                    problem: format!(
                        "min_m {:?} must lie below max_m {:?} on every axis, within \
                         ±{MAX_BIN_COORD_M} m",
                        b.min_m, b.max_m
                    ),
                });
            }
            policy.bin_box = Some(BinBox { min_m: b.min_m, max_m: b.max_m });
        }
        let g = self.gripper.unwrap_or_default();
        let dg = Gripper::default();
        policy.gripper = Gripper {
            radius_m: positive("pick.gripper.radius_m", g.radius_m, dg.radius_m, MAX_GRIPPER_M)?,
            length_m: positive("pick.gripper.length_m", g.length_m, dg.length_m, MAX_GRIPPER_M)?,
        };
        policy.max_rotation_sigma_rad = positive(
            "pick.max_rotation_sigma_rad",
            self.max_rotation_sigma_rad,
            policy.max_rotation_sigma_rad,
            std::f64::consts::PI,
        )?;
        policy.max_translation_sigma_m = positive(
            "pick.max_translation_sigma_m",
            self.max_translation_sigma_m,
            policy.max_translation_sigma_m,
            MAX_GRIPPER_M,
        )?;
        if let Some(deg) = self.max_approach_tilt_deg {
            let deg = positive("pick.max_approach_tilt_deg", Some(deg), deg, 180.0)?;
            policy.max_approach_tilt_rad = deg.to_radians();
        }
        policy.score_tie = fraction("pick.score_tie", self.score_tie, policy.score_tie)?;
        Ok(())
    }
}
