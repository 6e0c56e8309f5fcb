#!/usr/bin/env bash
# MoPR accuracy, ablations and speed in one run (issue #12 items 7, 8, 9; a benchmark, not a
# test): `glint reason` with every variant on one BOP dataset, then `glint eval` of each
# variant's CSV, printed as a markdown table; `glint reason` itself prints the wall time per
# image of each variant (the LINE-2D + ICP baseline is the anchor of the same run) with the
# per-stage split.
#
#   cargo build --release --bin glint
#   bash bench/mopr.sh DATASET OUT_DIR [VARIANTS] [-- extra glint reason options]
#
# VARIANTS defaults to every row of the paper's Tab. 1 plus ours and the baselines. Without a
# dataset, make one first, e.g. the mixed evaluation set of the README:
#   glint synth --parts all --scenes 2 --seed 0 --out totes
#   glint synth --parts all --scenes 2 --seed 0 --out totes --first-scene-id 20 \
#       --instances 14-18 --spawn-fraction 0.2
set -euo pipefail
dataset=${1:?usage: bench/mopr.sh DATASET OUT_DIR [VARIANTS] [-- glint reason options]}
out=${2:?usage: bench/mopr.sh DATASET OUT_DIR [VARIANTS] [-- glint reason options]}
variants=${3:-full,rotation-vector,no-symmetry,original-elbo,no-bounds,no-boundary,no-collision,no-occlusion-em,baseline,baseline-depth}
shift $(( $# < 3 ? $# : 3 ))
[ "${1:-}" = "--" ] && shift
glint=${GLINT:-target/release/glint}
mkdir -p "$out"
"$glint" reason --dataset "$dataset" --out "$out/results.csv" --ablation "$variants" "$@" | tee "$out/timing.txt"
echo
echo "| variant | precision % | recall % (≥ 0.5 visible) | recall % (BOP targets ≥ 0.1) | poses |"
echo "|---|---|---|---|---|"
IFS=, read -r -a list <<< "$variants"
for v in "${list[@]}"; do
  csv="$out/results_$v.csv"
  [ "${#list[@]}" = 1 ] && csv="$out/results.csv"
  "$glint" eval --dataset "$dataset" --results "$csv" --json > "$out/eval_$v.json"
  python3 - "$v" "$out/eval_$v.json" <<'EOF'
import json, sys
o = json.load(open(sys.argv[2]))["overall"]
print(f"| {sys.argv[1]} | {o['precision']:.1f} | {o['recall']:.1f} | {o['recall_targets']:.1f} | {o['n_est']} |")
EOF
done
