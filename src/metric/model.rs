//! The perceptual metric on the device (paper §III-C, DESIGN §6): an ONNX model (fp32 or the
//! static int8 QDQ export of `training/`) run by ONNX Runtime through `ort` with
//! `load-dynamic`, the runtime library taken from the PyPI `onnxruntime` wheel
//! (`reference/onnxruntime.md`).
//!
//! - The library path comes from the caller (the config's `[metric] ort_library`) or else from
//!   `ORT_DYLIB_PATH`; it is loaded once per process ([`ort_environment`]). A missing file, a
//!   file that is not ONNX Runtime, or a runtime older than this build's API is a
//!   [`MetricModelError`] naming the path and the expected version — never a panic, never a
//!   silent fallback.
//! - A [`MetricModel`] holds one session, created once and reused (`Session::run` takes
//!   `&mut self`, so it sits behind a mutex), and scores batches of crops per call.
//! - The model's inputs and output must carry the contract's names (`training/metric_io.json`);
//!   a model exported for another contract is refused at load.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::TensorRef;

use crate::metric::{MetricIo, MetricIoError};

/// Environment variable naming the ONNX Runtime library when the config does not.
pub const ORT_DYLIB_ENV: &str = "ORT_DYLIB_PATH";
/// The ONNX Runtime minor version this build's API needs at least (`ort` feature `api-22`).
pub const ORT_MIN_MINOR: u32 = 22;
/// The ONNX Runtime release glint is tested with (the `onnxruntime` wheel of
/// `training/requirements.txt`).
pub const ORT_TESTED_VERSION: &str = "1.32.0";
/// Crops per `Session::run` by default: large enough to amortize the call, small enough to
/// keep the activations of the 128×128 stages in cache.
pub const DEFAULT_BATCH: usize = 32;
/// Intra-op threads of a session by default (1: the daemon runs the metric beside the
/// reasoning worker; `reference/onnxruntime.md` measured spinning threads 2× slower under
/// load).
pub const DEFAULT_THREADS: usize = 1;

/// Errors of the metric runtime and model.
#[derive(Debug, thiserror::Error)]
pub enum MetricModelError {
    /// No library was configured and `ORT_DYLIB_PATH` is unset.
    #[error(
        "no ONNX Runtime library: pass --ort-library (daemon: [metric] ort_library) or set {ORT_DYLIB_ENV} to \
         libonnxruntime.so.{ORT_TESTED_VERSION} (from the onnxruntime wheel; \
         `training/ort_lib_path.sh` prints its path)"
    )]
    NoLibrary,
    /// The library could not be loaded or is not a usable ONNX Runtime.
    #[error(
        "ONNX Runtime library {}: {detail} (expected ONNX Runtime >= 1.{ORT_MIN_MINOR}, \
         tested with {ORT_TESTED_VERSION} from the onnxruntime wheel)",
        path.display()
    )]
    Library {
        /// The path tried.
        path: PathBuf,
        /// What went wrong.
        detail: String,
    },
    /// The runtime is already loaded from another library in this process.
    #[error(
        "ONNX Runtime is already loaded from {} in this process; cannot also load {}",
        loaded.display(),
        requested.display()
    )]
    OtherLibrary {
        /// The library in use.
        loaded: PathBuf,
        /// The one asked for.
        requested: PathBuf,
    },
    /// The model file is missing or ONNX Runtime rejects it.
    #[error("metric model {}: {detail}", path.display())]
    Model {
        /// The model file.
        path: PathBuf,
        /// What went wrong.
        detail: String,
    },
    /// The model's inputs or outputs are not the contract's.
    #[error("metric model {}: {detail} (contract: training/metric_io.json)", path.display())]
    Contract {
        /// The model file.
        path: PathBuf,
        /// The mismatch.
        detail: String,
    },
    /// The pinned contract is broken.
    #[error(transparent)]
    Io(#[from] MetricIoError),
    /// Inputs of the wrong length for the batch.
    #[error("metric batch: {detail}")]
    Batch {
        /// The mismatch.
        detail: String,
    },
    /// Inference failed.
    #[error("metric model {}: inference: {detail}", path.display())]
    Run {
        /// The model file.
        path: PathBuf,
        /// ONNX Runtime's message.
        detail: String,
    },
}

/// How sessions are made.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RuntimeOptions {
    /// The ONNX Runtime library; `None` = `ORT_DYLIB_PATH`.
    pub library: Option<PathBuf>,
    /// Intra-op threads per session ([`DEFAULT_THREADS`]).
    pub threads: usize,
    /// Crops per run ([`DEFAULT_BATCH`]).
    pub batch: usize,
}

impl Default for RuntimeOptions {
    fn default() -> Self {
        Self { library: None, threads: DEFAULT_THREADS, batch: DEFAULT_BATCH }
    }
}

/// The process's one ONNX Runtime environment and the library it came from.
static ENVIRONMENT: Mutex<Option<(PathBuf, Environment)>> = Mutex::new(None);

/// The library path: the given one, else `ORT_DYLIB_PATH`; made absolute (ort resolves a
/// relative path against the executable's folder, which is never what a config means).
fn library_path(library: Option<&Path>) -> Result<PathBuf, MetricModelError> {
    let path = match library {
        Some(p) => p.to_path_buf(),
        None => std::env::var_os(ORT_DYLIB_ENV)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
            .ok_or(MetricModelError::NoLibrary)?,
    };
    if !path.is_file() {
        return Err(MetricModelError::Library { path, detail: "no such file".into() });
    }
    std::fs::canonicalize(&path)
        .map_err(|e| MetricModelError::Library { path: path.clone(), detail: e.to_string() })
}

/// Loads ONNX Runtime from `library` (or `ORT_DYLIB_PATH`) once per process and returns the
/// environment; later calls with the same library reuse it.
///
/// # Errors
/// [`MetricModelError::NoLibrary`], [`MetricModelError::Library`] (missing, not ONNX Runtime,
/// too old), [`MetricModelError::OtherLibrary`].
pub fn ort_environment(library: Option<&Path>) -> Result<Environment, MetricModelError> {
    let path = library_path(library)?;
    let mut slot = ENVIRONMENT.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some((loaded, env)) = slot.as_ref() {
        if *loaded == path {
            return Ok(env.clone());
        }
        return Err(MetricModelError::OtherLibrary { loaded: loaded.clone(), requested: path });
    }
    let lib_err = |detail: String| MetricModelError::Library { path: path.clone(), detail };
    let env = ort::init_from(&path)
        .map_err(|e| lib_err(e.to_string()))?
        .with_name("glint-metric")
        .build()
        .map_err(|e| lib_err(e.to_string()))?;
    *slot = Some((path, env.clone()));
    Ok(env)
}

/// One loaded metric model: a reusable session and the contract's tensor names.
#[derive(Debug)]
pub struct MetricModel {
    session: Mutex<Session>,
    path: PathBuf,
    io: MetricIo,
    batch: usize,
}

impl MetricModel {
    /// Loads `path` with `options` (the runtime is loaded first if it is not yet).
    ///
    /// # Errors
    /// The runtime's errors; [`MetricModelError::Model`] for a missing or invalid model;
    /// [`MetricModelError::Contract`] when its tensors are not the contract's.
    pub fn load(path: &Path, options: &RuntimeOptions) -> Result<Self, MetricModelError> {
        let io = MetricIo::pinned()?;
        if !path.is_file() {
            return Err(MetricModelError::Model {
                path: path.to_path_buf(),
                detail: "no such file".into(),
            });
        }
        let env = ort_environment(options.library.as_deref())?;
        let model_err =
            |detail: String| MetricModelError::Model { path: path.to_path_buf(), detail };
        let session = build_session(&env, path, options.threads.max(1))
            .map_err(|e| model_err(e.to_string()))?;
        let inputs: Vec<&str> = session.inputs().iter().map(|o| o.name()).collect();
        let outputs: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
        let want_in = [io.render_input(), io.image_input()];
        if inputs.len() != 2 || !want_in.iter().all(|n| inputs.contains(n)) {
            return Err(MetricModelError::Contract {
                path: path.to_path_buf(),
                detail: format!("inputs {inputs:?}, expected {want_in:?}"),
            });
        }
        if !outputs.contains(&io.score_output()) {
            return Err(MetricModelError::Contract {
                path: path.to_path_buf(),
                detail: format!("outputs {outputs:?}, expected [{:?}]", io.score_output()),
            });
        }
        Ok(Self {
            session: Mutex::new(session),
            path: path.to_path_buf(),
            io,
            batch: options.batch.max(1),
        })
    }

    /// The pinned contract the model was checked against.
    pub fn io(&self) -> &MetricIo {
        &self.io
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Values of one prepared input (2 × 128 × 128).
    pub fn input_len(&self) -> usize {
        let s = self.io.crop.size_px as usize;
        2 * s * s
    }

    /// Scores `n` (render, image) pairs: `render` and `image` hold `n` prepared inputs each
    /// (`[n, 2, 128, 128]`, as [`crate::metric::crop::CropPreparer`] makes them). Runs in
    /// batches of the configured size.
    ///
    /// # Errors
    /// [`MetricModelError::Batch`] for inputs of the wrong length; [`MetricModelError::Run`].
    pub fn score(&self, render: &[f32], image: &[f32]) -> Result<Vec<f32>, MetricModelError> {
        let len = self.input_len();
        if render.len() != image.len() || !render.len().is_multiple_of(len) {
            return Err(MetricModelError::Batch {
                detail: format!(
                    "{} render and {} image values: both must be the same multiple of {len}",
                    render.len(),
                    image.len()
                ),
            });
        }
        let n = render.len() / len;
        let mut out = Vec::with_capacity(n);
        let mut session = self.session.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let size = i64::from(self.io.crop.size_px);
        for (r, g) in render.chunks(self.batch * len).zip(image.chunks(self.batch * len)) {
            let shape = [(r.len() / len) as i64, 2, size, size];
            let run_err = |e: ort::Error| MetricModelError::Run {
                path: self.path.clone(),
                detail: e.to_string(),
            };
            let rt = TensorRef::from_array_view((shape, r)).map_err(run_err)?;
            let gt = TensorRef::from_array_view((shape, g)).map_err(run_err)?;
            let outputs = session
                .run(ort::inputs![self.io.render_input() => rt, self.io.image_input() => gt])
                .map_err(run_err)?;
            let (_, scores) =
                outputs[self.io.score_output()].try_extract_tensor::<f32>().map_err(run_err)?;
            if scores.len() != r.len() / len {
                return Err(MetricModelError::Run {
                    path: self.path.clone(),
                    detail: format!("{} scores for {} pairs", scores.len(), r.len() / len),
                });
            }
            out.extend_from_slice(scores);
        }
        Ok(out)
    }
}

/// A session with every graph optimization, `threads` intra-op threads that do not spin, one
/// inter-op thread.
fn build_session(env: &Environment, path: &Path, threads: usize) -> ort::Result<Session> {
    Session::builder(env)?
        .with_optimization_level(GraphOptimizationLevel::All)?
        .with_intra_threads(threads)?
        .with_inter_threads(1)?
        .with_intra_op_spinning(false)?
        .commit_from_file(path)
}
