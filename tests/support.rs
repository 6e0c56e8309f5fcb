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

/// The ONNX Runtime library: `$ORT_DYLIB_PATH`, else `training/ort_lib_path.sh`'s.
pub fn ort_library() -> PathBuf {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return PathBuf::from(p);
    }
    let out = Command::new("bash")
        .arg(repo_root().join("training/ort_lib_path.sh"))
        .output()
        .expect("running training/ort_lib_path.sh");
    assert!(
        out.status.success(),
        "the metric tests need the onnxruntime wheel's library: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
}
