#!/usr/bin/env bash
# Incremental MoPR against full MoPR on the same pick-sequence images (issue #14 item 3; a
# benchmark, not a test): `glint synth --pick-sequence` makes one tote per library part per
# round (each seen after 0..PICKS picks, fixed camera), `glint reason --ablation
# full,incremental` runs both variants on every image in one process (frame 0 of a sequence
# full in both; every later frame incremental from the previous one), then `glint eval`
# scores each. `glint reason` prints the time per incremental update against the full run
# on the same images.
#
#   cargo build --release --bin glint
#   bash bench/incremental.sh OUT_DIR [ROUNDS] [PICKS] [SEED]
#
# Defaults: 3 rounds of the 10 library parts with 6 picks each (30 sequences, 210 images),
# seed 1000 (not the seeds the incremental defaults were chosen on).
set -euo pipefail
out=${1:?usage: bench/incremental.sh OUT_DIR [ROUNDS] [PICKS] [SEED]}
rounds=${2:-3}
picks=${3:-6}
seed=${4:-1000}
glint=${GLINT:-target/release/glint}
mkdir -p "$out"
ds="$out/sequences"
if [ ! -d "$ds/test" ]; then
  for r in $(seq 0 $((rounds - 1))); do
    # One scene per part per round; ids continue where the previous round stopped.
    "$glint" synth --parts all --scenes 1 --pick-sequence "$picks" --seed $((seed + 100 * r)) \
      --first-scene-id $((10 * r)) --out "$ds" | tail -1
  done
fi
"$glint" reason --dataset "$ds" --out "$out/results.csv" --ablation full,incremental \
  --candidates "$out/candidates" | tee "$out/timing.txt"
echo
echo "| variant | precision % | recall % (≥ 0.5 visible) | poses |"
echo "|---|---|---|---|"
for v in full incremental; do
  "$glint" eval --dataset "$ds" --results "$out/results_$v.csv" --json > "$out/eval_$v.json"
  python3 - "$v" "$out/eval_$v.json" <<'PY'
import json, sys
o = json.load(open(sys.argv[2]))["overall"]
print(f"| {sys.argv[1]} | {o['precision']:.1f} | {o['recall']:.1f} | {o['n_est']} |")
PY
done
