//! Shared helpers for the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::Command;

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `../shared/models/public` (real CAD meshes, BOP layout, mm).
pub fn shared_models() -> PathBuf {
    repo_root().join("../shared/models/public")
}

/// `tests/data`.
pub fn test_data() -> PathBuf {
    repo_root().join("tests/data")
}

/// The Python interpreter for parity tests: `$GLINT_PYTHON`, else `<repo>/.venv/bin/python`
/// (created by `.ci/run`). Panics with a clear message if neither exists, so a parity test
/// can never pass silently without its reference.
pub fn python() -> PathBuf {
    if let Ok(p) = std::env::var("GLINT_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = repo_root().join(".venv/bin/python");
    assert!(
        venv.exists(),
        "parity tests need the Python reference environment: run `bash .ci/run` once \
         (creates .venv with numpy, scikit-learn, opencv) or set GLINT_PYTHON"
    );
    venv
}

/// Runs `training/SCRIPT` (which prints a path) and returns the path; `what` names the need
/// in the failure message.
fn training_script_path(script: &str, what: &str) -> PathBuf {
    let out = Command::new("bash")
        .arg(repo_root().join("training").join(script))
        .output()
        .unwrap_or_else(|e| panic!("running training/{script}: {e}"));
    assert!(
        out.status.success(),
        "{what} (training/{script}, run by .ci/run): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
}

/// The training venv's python: `$GLINT_TRAIN_PYTHON`, else `training/setup_venv.sh`'s.
pub fn train_python() -> PathBuf {
    match std::env::var_os("GLINT_TRAIN_PYTHON") {
        Some(p) => PathBuf::from(p),
        None => training_script_path("setup_venv.sh", "the metric tests need the training venv"),
    }
}

/// The ONNX Runtime library: `$ORT_DYLIB_PATH`, else `training/ort_lib_path.sh`'s.
pub fn ort_library() -> PathBuf {
    match std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        Some(p) => PathBuf::from(p),
        None => training_script_path(
            "ort_lib_path.sh",
            "the metric tests need the onnxruntime wheel's library",
        ),
    }
}
