//! ONNX Runtime for the learned models (the perceptual metric, DESIGN §6, and the instance
//! segmenter, issue #17): the one runtime library of the process and the session builder
//! both use, through `ort` with `load-dynamic` and the library of the PyPI `onnxruntime` wheel
//! (`reference/onnxruntime.md`).
//!
//! - The library path comes from the caller (a config key or a `--ort-library` option) or
//!   else from `ORT_DYLIB_PATH`; it is loaded once per process ([`ort_environment`]). A
//!   missing file, a file that is not ONNX Runtime, or a runtime older than this build's API
//!   is an [`OnnxError`] naming the path and the expected version — never a panic, never a
//!   silent fallback.
//! - [`build_session`]: every graph optimization, a given number of intra-op threads that do
//!   not spin (the daemon runs models beside the reasoning worker), one inter-op thread.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;

/// Environment variable naming the ONNX Runtime library when the config does not.
pub const ORT_DYLIB_ENV: &str = "ORT_DYLIB_PATH";
/// The ONNX Runtime minor version this build's API needs at least (`ort` feature `api-22`).
pub const ORT_MIN_MINOR: u32 = 22;
/// The ONNX Runtime release glint is tested with (the `onnxruntime` wheel of
/// `training/requirements.txt`).
pub const ORT_TESTED_VERSION: &str = "1.32.0";

/// Errors of loading the runtime library.
#[derive(Debug, thiserror::Error)]
pub enum OnnxError {
    /// No library was configured and `ORT_DYLIB_PATH` is unset.
    #[error(
        "no ONNX Runtime library: pass --ort-library (daemon: the `*_ort_library` key of the \
         model) or set {ORT_DYLIB_ENV} to libonnxruntime.so.{ORT_TESTED_VERSION} (from the \
         onnxruntime wheel; `training/ort_lib_path.sh` prints its path)"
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
}

/// The process's one ONNX Runtime environment and the library it came from.
static ENVIRONMENT: Mutex<Option<(PathBuf, Environment)>> = Mutex::new(None);

/// The library path: the given one, else `ORT_DYLIB_PATH`; made absolute (ort resolves a
/// relative path against the executable's folder, which is never what a config means).
fn library_path(library: Option<&Path>) -> Result<PathBuf, OnnxError> {
    let path = match library {
        Some(p) => p.to_path_buf(),
        None => std::env::var_os(ORT_DYLIB_ENV)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
            .ok_or(OnnxError::NoLibrary)?,
    };
    if !path.is_file() {
        return Err(OnnxError::Library { path, detail: "no such file".into() });
    }
    std::fs::canonicalize(&path)
        .map_err(|e| OnnxError::Library { path: path.clone(), detail: e.to_string() })
}

/// Loads ONNX Runtime from `library` (or `ORT_DYLIB_PATH`) once per process and returns the
/// environment; later calls with the same library reuse it.
///
/// # Errors
/// [`OnnxError::NoLibrary`], [`OnnxError::Library`] (missing, not ONNX Runtime, too old),
/// [`OnnxError::OtherLibrary`].
pub fn ort_environment(library: Option<&Path>) -> Result<Environment, OnnxError> {
    let path = library_path(library)?;
    let mut slot = ENVIRONMENT.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some((loaded, env)) = slot.as_ref() {
        if *loaded == path {
            return Ok(env.clone());
        }
        return Err(OnnxError::OtherLibrary { loaded: loaded.clone(), requested: path });
    }
    let lib_err = |detail: String| OnnxError::Library { path: path.clone(), detail };
    let env = ort::init_from(&path)
        .map_err(|e| lib_err(e.to_string()))?
        .with_name("glint")
        .build()
        .map_err(|e| lib_err(e.to_string()))?;
    *slot = Some((path, env.clone()));
    Ok(env)
}

/// A session for the model file at `path`: every graph optimization, `threads` intra-op
/// threads that do not spin, one inter-op thread.
///
/// # Errors
/// ONNX Runtime's error for a model it cannot read.
pub fn build_session(env: &Environment, path: &Path, threads: usize) -> ort::Result<Session> {
    Session::builder(env)?
        .with_optimization_level(GraphOptimizationLevel::All)?
        .with_intra_threads(threads.max(1))?
        .with_inter_threads(1)?
        .with_intra_op_spinning(false)?
        .commit_from_file(path)
}

/// The names of a session's inputs and outputs.
pub fn tensor_names(session: &Session) -> (Vec<String>, Vec<String>) {
    (
        session.inputs().iter().map(|o| o.name().to_string()).collect(),
        session.outputs().iter().map(|o| o.name().to_string()).collect(),
    )
}
