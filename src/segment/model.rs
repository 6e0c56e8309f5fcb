//! The learned instance segmenter on the device (issue #17): the ONNX model `training/`
//! exports (fp32, or its static int8 QDQ version) run through `ort` with the process's ONNX
//! Runtime library ([`crate::onnx`]), between the contract's frame preparation
//! ([`super::prepare`]) and decoding ([`super::decode`]).
//!
//! - One session per model, created once and reused (`Session::run` takes `&mut self`, so it
//!   sits behind a mutex); one frame per run.
//! - The model's input and outputs must carry the contract's names
//!   (`training/segment_io.json`); a model exported for another contract is refused at load.
//! - The output is the same [`Segmentation`] the classical baseline gives, so MoPR, the
//!   boundaries and the evaluation take either.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use ort::session::Session;
use ort::value::TensorRef;

use super::decode::{decode, SegmentOutputs};
use super::io::{SegmentIo, SegmentIoError, INPUT_CHANNELS};
use super::prepare::prepare;
use super::{SegmentError, SegmentFrame, Segmentation, StageTimes};
use crate::onnx::{build_session, ort_environment, tensor_names, OnnxError};

/// Intra-op threads of a segmenter session by default: a frame is segmented before MoPR
/// starts on it, so nothing of the reasoning worker runs beside it and both cores of the edge
/// box help.
pub const DEFAULT_SEGMENT_THREADS: usize = 2;

/// The shipped fp32 model, relative to the repository (or install) root.
pub const DEFAULT_SEGMENT_MODEL: &str = "models/segment/segment_fp32.onnx";

/// Errors of the segmenter model.
#[derive(Debug, thiserror::Error)]
pub enum SegmentModelError {
    /// The ONNX Runtime library could not be loaded.
    #[error(transparent)]
    Runtime(#[from] OnnxError),
    /// The model file is missing or ONNX Runtime rejects it.
    #[error("segmentation model {}: {detail}", path.display())]
    Model {
        /// The model file.
        path: PathBuf,
        /// What went wrong.
        detail: String,
    },
    /// The model's inputs or outputs are not the contract's.
    #[error("segmentation model {}: {detail} (contract: training/segment_io.json)", path.display())]
    Contract {
        /// The model file.
        path: PathBuf,
        /// The mismatch.
        detail: String,
    },
    /// The pinned contract is broken.
    #[error(transparent)]
    Io(#[from] SegmentIoError),
    /// The frame cannot be segmented (buffer sizes, too small).
    #[error(transparent)]
    Frame(#[from] SegmentError),
    /// Inference failed.
    #[error("segmentation model {}: inference: {detail}", path.display())]
    Run {
        /// The model file.
        path: PathBuf,
        /// ONNX Runtime's message.
        detail: String,
    },
}

/// How the session is made.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SegmentRuntime {
    /// The ONNX Runtime library; `None` = `ORT_DYLIB_PATH`.
    pub library: Option<PathBuf>,
    /// Intra-op threads ([`DEFAULT_SEGMENT_THREADS`]).
    pub threads: usize,
}

impl Default for SegmentRuntime {
    fn default() -> Self {
        Self { library: None, threads: DEFAULT_SEGMENT_THREADS }
    }
}

/// The raw outputs of one frame, as the model gave them.
#[derive(Debug, Clone, PartialEq)]
pub struct RawOutputs {
    /// Foreground logits.
    pub foreground: Vec<f32>,
    /// Centre heatmap.
    pub center: Vec<f32>,
    /// Offsets, dx plane then dy plane.
    pub offset: Vec<f32>,
}

impl RawOutputs {
    /// Borrowed, for [`decode`].
    pub fn planes(&self) -> SegmentOutputs<'_> {
        SegmentOutputs { foreground: &self.foreground, center: &self.center, offset: &self.offset }
    }
}

/// One loaded segmenter.
#[derive(Debug)]
pub struct SegmentModel {
    session: Mutex<Session>,
    path: PathBuf,
    io: SegmentIo,
}

impl SegmentModel {
    /// Loads `path` (the runtime is loaded first if it is not yet).
    ///
    /// # Errors
    /// The runtime's errors; [`SegmentModelError::Model`] for a missing or invalid model;
    /// [`SegmentModelError::Contract`] when its tensors are not the contract's.
    pub fn load(path: &Path, runtime: &SegmentRuntime) -> Result<Self, SegmentModelError> {
        let io = SegmentIo::pinned()?;
        let model_err =
            |detail: String| SegmentModelError::Model { path: path.to_path_buf(), detail };
        if !path.is_file() {
            return Err(model_err(format!(
                "no such file (the shipped model is {DEFAULT_SEGMENT_MODEL}; \
                 training/make_default_segmenter.sh rebuilds it)"
            )));
        }
        let env = ort_environment(runtime.library.as_deref())?;
        let session =
            build_session(&env, path, runtime.threads).map_err(|e| model_err(e.to_string()))?;
        let (inputs, outputs) = tensor_names(&session);
        let want_in = [io.input_name()];
        let want_out = io.output_names();
        if inputs != want_in || !want_out.iter().all(|n| outputs.iter().any(|o| o == n)) {
            return Err(SegmentModelError::Contract {
                path: path.to_path_buf(),
                detail: format!(
                    "inputs {inputs:?}, outputs {outputs:?}; expected {want_in:?} and {want_out:?}"
                ),
            });
        }
        Ok(Self { session: Mutex::new(session), path: path.to_path_buf(), io })
    }

    /// The pinned contract the model was checked against.
    pub fn io(&self) -> &SegmentIo {
        &self.io
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Runs the network on one prepared input (`[5, 360, 640]`, as [`prepare`] makes it).
    ///
    /// # Errors
    /// [`SegmentModelError::Run`] for an input of the wrong length or a failed run.
    pub fn infer(&self, input: &[f32]) -> Result<RawOutputs, SegmentModelError> {
        let run_err = |detail: String| SegmentModelError::Run { path: self.path.clone(), detail };
        if input.len() != self.io.input_len() {
            return Err(run_err(format!(
                "{} input values, expected {}",
                input.len(),
                self.io.input_len()
            )));
        }
        let p = &self.io.prepare;
        let shape = [1, INPUT_CHANNELS as i64, i64::from(p.height), i64::from(p.width)];
        let mut session = self.session.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let x = TensorRef::from_array_view((shape, input)).map_err(|e| run_err(e.to_string()))?;
        let outputs = session
            .run(ort::inputs![self.io.input_name() => x])
            .map_err(|e| run_err(e.to_string()))?;
        let [fg, center, offset] = self.io.output_names();
        let n = self.io.output_pixels();
        let plane = |name: &str, len: usize| {
            let (_, v) =
                outputs[name].try_extract_tensor::<f32>().map_err(|e| run_err(e.to_string()))?;
            if v.len() != len {
                return Err(run_err(format!("output {name}: {} values, expected {len}", v.len())));
            }
            Ok(v.to_vec())
        };
        Ok(RawOutputs {
            foreground: plane(fg, n)?,
            center: plane(center, n)?,
            offset: plane(offset, 2 * n)?,
        })
    }

    /// Segments one frame: prepare, run, decode. Instances are scored by their centre peak.
    ///
    /// # Errors
    /// [`SegmentModelError::Frame`] for a frame that does not fit, [`SegmentModelError::Run`].
    pub fn segment(&self, frame: &SegmentFrame<'_>) -> Result<Segmentation, SegmentModelError> {
        let t0 = Instant::now();
        let (width, height) = frame.checked_size()?;
        let input = prepare(frame, &self.io)?;
        let t1 = Instant::now();
        let raw = self.infer(&input)?;
        let t2 = Instant::now();
        let decoded = decode(&raw.planes(), &self.io.decode, width, height)?;
        let t3 = Instant::now();
        let secs = |a: Instant, b: Instant| (b - a).as_secs_f64();
        Ok(Segmentation {
            masks: decoded.masks,
            instances: decoded.instances,
            planes: Vec::new(),
            timings: StageTimes {
                total_s: secs(t0, t3),
                stages: vec![
                    ("prepare", secs(t0, t1)),
                    ("network", secs(t1, t2)),
                    ("decode", secs(t2, t3)),
                ],
            },
        })
    }
}
