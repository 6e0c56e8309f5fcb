#!/usr/bin/env bash
# Creates the training venv when it is missing, brings it to training/requirements.txt when the
# lock changed (a stamp holds the lock's hash), and prints the venv's python. The venv lives
# outside the clone, under the user cache folder, so CI and later checkouts reuse it:
#   ${GLINT_TRAIN_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/glint/venv-train}
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="${GLINT_TRAIN_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/glint/venv-train}"
req="$here/requirements.txt"
stamp="$venv/.glint-requirements.sha256"
want="$(sha256sum "$req" | cut -d' ' -f1)"
if [ ! -x "$venv/bin/python" ]; then
  base="$(command -v python3.11 || command -v python3)"
  if ! "$base" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
    echo "setup_venv.sh: $base is not Python 3.11 (the lock is for cp311)" >&2
    exit 1
  fi
  mkdir -p "$(dirname "$venv")"
  "$base" -m venv "$venv"
fi
if [ "$(cat "$stamp" 2>/dev/null || true)" != "$want" ]; then
  echo "setup_venv.sh: installing training/requirements.txt into $venv (first time: ~4 GB)" >&2
  "$venv/bin/python" -m pip install -q --disable-pip-version-check --no-deps -r "$req" >&2
  echo "$want" > "$stamp"
fi
echo "$venv/bin/python"
