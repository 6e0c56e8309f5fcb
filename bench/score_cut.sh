#!/usr/bin/env bash
# Precision / recall of one `glint reason --min-score 0` results CSV at several minimum scores
# (issue #12; a benchmark helper, not a test): keeps the rows whose score column is at least
# each CUT and scores them with `glint eval`. The poses kept are those `--min-score CUT` would
# report (the minimum score only removes poses after the reasoning), so one run gives the
# whole precision / recall trade-off.
#
#   bash bench/score_cut.sh DATASET RESULTS.csv CUT [CUT ...]
set -euo pipefail
dataset=${1:?usage: bench/score_cut.sh DATASET RESULTS.csv CUT [CUT ...]}
csv=${2:?usage: bench/score_cut.sh DATASET RESULTS.csv CUT [CUT ...]}
shift 2
[ $# -gt 0 ] || { echo "usage: bench/score_cut.sh DATASET RESULTS.csv CUT [CUT ...]" >&2; exit 2; }
glint=${GLINT:-target/release/glint}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
echo "| minimum score | precision % | recall % (≥ 0.5 visible) | poses |"
echo "|---|---|---|---|"
for cut in "$@"; do
  awk -F, -v cut="$cut" 'NR == 1 || $4 >= cut' "$csv" > "$tmp/cut.csv"
  "$glint" eval --dataset "$dataset" --results "$tmp/cut.csv" --json > "$tmp/eval.json"
  python3 - "$cut" "$tmp/eval.json" <<'PY'
import json, sys
o = json.load(open(sys.argv[2]))["overall"]
print(f"| {sys.argv[1]} | {o['precision']:.1f} | {o['recall']:.1f} | {o['n_est']} |")
PY
done
