#!/usr/bin/env bash
# Rebuilds the shipped default metric (models/metric/) from scratch at small scale:
# simulated scenes -> glint metric-data -> WR-InfoNCE training -> ONNX -> int8 -> parity.
#   training/make_default_model.sh [WORK_DIR]     (default /tmp/glint-metric)
# GLINT (default target/release/glint) is the glint binary; everything is seeded.
# T⁰ comes from MoPR on the dense depth and the predicted masks (--poses mopr: the paper's
# metric learning stage; no ground truth is used for training).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
work="${1:-/tmp/glint-metric}"
glint="${GLINT:-$root/target/release/glint}"
py="$("$root/training/setup_venv.sh")"
out="$root/models/metric"
mkdir -p "$work" "$out"
cd "$root/training"
# Scenes 0-15 train, 16-21 validation (never trained on): int8 calibration on 16-18, the
# fp32/int8 parity report on 19-21; 22-29 unused.
[ -d "$work/ds" ] || nice "$glint" synth --parts zigzag --scenes 30 --seed 0 --out "$work/ds"
[ -f "$work/val.glmd" ] || nice "$glint" metric-data --dataset "$work/ds" --scenes 16-21 --seed 2 --poses mopr --out "$work/val.glmd"
[ -f "$work/train.glmd" ] || nice "$glint" metric-data --dataset "$work/ds" --scenes 0-15 --seed 1 --poses mopr --out "$work/train.glmd"
nice "$py" -m glint_metric.stats --data "$work/train.glmd" > "$work/stats.json"
nice "$py" -m glint_metric.train --data "$work/train.glmd" --val "$work/val.glmd" --loss wr \
  --epochs 2 --samples 13 --batch-windows 4 --width 0.25 --seed 0 --threads 1 --out "$work/runs/wr"
nice "$py" -m glint_metric.export onnx --checkpoint "$work/runs/wr/model.pt" --out "$out/metric_fp32.onnx"
nice "$py" -m glint_metric.export int8 --fp32 "$out/metric_fp32.onnx" --calib "$work/val.glmd" \
  --scenes 16-18 --windows 16 --seed 0 --out "$out/metric_int8.onnx"
nice "$py" -m glint_metric.export parity --fp32 "$out/metric_fp32.onnx" --int8 "$out/metric_int8.onnx" \
  --data "$work/val.glmd" --scenes 19-21 --out "$out/parity.json"
cp "$work/runs/wr/loss.png" "$out/loss.png"
cp "$work/runs/wr/history.json" "$out/history.json"
echo "models in $out"
