//! The perceptual metric on the device (paper §III-C, DESIGN §6): an ONNX model (fp32 or the
//! static int8 QDQ export of `training/`) run by ONNX Runtime through `ort` with
//! `load-dynamic`, the runtime library taken from the PyPI `onnxruntime` wheel
//! (`reference/onnxruntime.md`).
//!
//! - The runtime library is loaded by [`crate::onnx`] (the config's `[reason]
//!   metric_ort_library`, else `ORT_DYLIB_PATH`); its errors name the path and the expected
//!   version — never a panic, never a silent fallback.
//! - A [`MetricModel`] holds one session, created once and reused (`Session::run` takes
//!   `&mut self`, so it sits behind a mutex), and scores batches of crops per call.
//! - The model's inputs and output must carry the contract's names (`training/metric_io.json`);
//!   a model exported for another contract is refused at load.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::session::Session;
use ort::value::TensorRef;

use crate::metric::{MetricIo, MetricIoError};
use crate::onnx::{build_session, ort_environment, tensor_names, OnnxError};

pub use crate::onnx::{ORT_DYLIB_ENV, ORT_MIN_MINOR, ORT_TESTED_VERSION};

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
    /// The ONNX Runtime library could not be loaded.
    #[error(transparent)]
    Runtime(#[from] OnnxError),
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
        let (inputs, outputs) = tensor_names(&session);
        let want_in = [io.render_input(), io.image_input()];
        if inputs.len() != 2 || !want_in.iter().all(|n| inputs.iter().any(|i| i == n)) {
            return Err(MetricModelError::Contract {
                path: path.to_path_buf(),
                detail: format!("inputs {inputs:?}, expected {want_in:?}"),
            });
        }
        if !outputs.iter().any(|o| o == io.score_output()) {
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
