#!/usr/bin/env bash
# Rebuilds the shipped default segmenter (models/segment/) from scratch at small scale
# (issue #17): simulated totes of the library parts -> training -> ONNX -> int8 -> parity.
#   training/make_default_segmenter.sh [WORK_DIR]     (default /tmp/glint-segment)
# GLINT (default target/release/glint) is the glint binary; everything is seeded. The unseen
# test parts (the CAD meshes of ../shared/models/public) are never trained on; the last step
# only measures them (Python's decode; the official figures: glint segment-eval).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
work="${1:-/tmp/glint-segment}"
glint="${GLINT:-$root/target/release/glint}"
py="$("$root/training/setup_venv.sh")"
out="$root/models/segment"
models="${CAD_MODELS:-$root/../shared/models/public}"
epochs="${EPOCHS:-12}"
steps="${STEPS_PER_EPOCH:-200}"
mkdir -p "$work" "$out"
cd "$root/training"
synth() { local name="$1"; shift; [ -d "$work/$name" ] || nice "$glint" synth "$@" --out "$work/$name"; }
# Training data: the 10 library parts, sparse totes and dense piles, both LC depth models,
# mixed totes; each set its own seed.
synth sparse_real --parts all --scenes 12 --seed 100 --lc-model realistic
synth sparse_holes --parts all --scenes 8 --seed 200 --lc-model holes
synth dense_real --parts all --scenes 10 --seed 300 --instances 14-20 --spawn-fraction 0.2 --lc-model realistic
synth dense_holes --parts all --scenes 6 --seed 400 --instances 14-20 --spawn-fraction 0.2 --lc-model holes
synth mixed_real --parts all --mixed --scenes 20 --seed 500 --lc-model realistic
# Validation (library parts, never trained on): per-epoch figures, int8 calibration, parity.
synth val --parts all --scenes 2 --seed 900 --lc-model realistic
train="$work/sparse_real,$work/sparse_holes,$work/dense_real,$work/dense_holes,$work/mixed_real"
nice "$py" -m glint_segment.train --data "$train" --val "$work/val" --epochs "$epochs" \
  --steps-per-epoch "$steps" --batch 8 --crop 160x256 --seed 0 --threads 1 --out "$work/runs/seg"
nice "$py" -m glint_segment.export onnx --checkpoint "$work/runs/seg/model.pt" --out "$out/segment_fp32.onnx"
nice "$py" -m glint_segment.export int8 --fp32 "$out/segment_fp32.onnx" --calib "$work/val" \
  --images 16 --seed 0 --out "$out/segment_int8.onnx"
nice "$py" -m glint_segment.export parity --fp32 "$out/segment_fp32.onnx" --int8 "$out/segment_int8.onnx" \
  --data "$work/val" --out "$out/parity.json"
cp "$work/runs/seg/loss.png" "$out/loss.png"
cp "$work/runs/seg/history.json" "$out/history.json"
# Unseen parts: the CAD meshes (obj 4's mesh is refused by synth).
if [ -d "$models" ]; then
  synth cad_test --models "$models" --obj-id 1,2,3,5 --scenes 2 --seed 7
  synth cad_holes --models "$models" --obj-id 1,2,3,5 --scenes 3 --seed 11 --lc-model holes
  synth cad_dense --models "$models" --obj-id 1,2,3,5 --scenes 2 --seed 8 --instances 14-20 --spawn-fraction 0.2
  for m in fp32 int8; do
    nice "$py" -m glint_segment.evaluate --model "$out/segment_$m.onnx" \
      --data "$work/cad_test,$work/cad_holes,$work/cad_dense" --out "$work/cad_$m.json"
  done
fi
echo "models in $out"
