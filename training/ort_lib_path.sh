#!/usr/bin/env bash
# Prints the absolute path of the ONNX Runtime shared library shipped in the training venv's
# onnxruntime wheel (onnxruntime/capi/libonnxruntime.so.<version>), for ORT_DYLIB_PATH:
#   export ORT_DYLIB_PATH="$(training/ort_lib_path.sh)"
set -euo pipefail
py="$("$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)/setup_venv.sh")"
"$py" - <<'PY'
import glob
import os
import sys

import onnxruntime

capi = os.path.join(os.path.dirname(onnxruntime.__file__), "capi")
libs = [p for p in glob.glob(os.path.join(capi, "libonnxruntime.so.*")) if not p.endswith(".py")]
want = os.path.join(capi, "libonnxruntime.so." + onnxruntime.__version__)
if want not in libs:
    sys.exit(f"ort_lib_path.sh: {want} not found (have {libs})")
print(want)
PY
