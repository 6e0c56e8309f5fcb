#!/usr/bin/env bash
# The paper's Fig. 7 on our totes (issue #13 item 6; a benchmark, not a test): ADD-S (0.1 d)
# precision and recall of the final poses when MoPR's candidates are chosen by its own best Ẽ
# and by sliding-window voting with each metric — ours (WR-InfoNCE, the shipped model),
# Ours-s (single-object crops), Ranking InfoNCE, the pose-conditioned triplet loss and the
# general perceptual metric (GPM, random AlexNet: nothing can be downloaded here).
#
#   cargo build --release --bin glint
#   bash bench/fig7.sh [WORK_DIR]          (default /tmp/glint-fig7; steps already done are kept)
#
# Training data and settings are the shipped model's (training/make_default_model.sh: zigzag,
# scenes 0-15 train, 16-21 validation, seed 0, T⁰ from MoPR on HC depth: no ground truth);
# the baselines are trained with the same
# settings on the same windows (Ours-s on the single-object crops of the same scenes). The
# test totes are never trained on (seed 7): FIG7_SCENES sparse (default 8) and FIG7_DENSE
# dense piles (default 6, 20-24 parts); LC depth, predicted masks. Precision and recall at
# ADD-S < 0.1 d (BOP), and at 0.05 d and 0.02 d, which tell apart choices among candidates
# that all lie within 0.1 d of each other. Writes WORK_DIR/fig7.md (the README table) and
# WORK_DIR/fig7.png (the bar chart).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
work="$(mkdir -p "${1:-/tmp/glint-fig7}" && cd "${1:-/tmp/glint-fig7}" && pwd)"
glint="${GLINT:-$root/target/release/glint}"
py="$("$root/training/setup_venv.sh")"
ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$("$root/training/ort_lib_path.sh")}"
export ORT_DYLIB_PATH
scenes="${FIG7_SCENES:-8}"
dense="${FIG7_DENSE:-6}"
train_opts=(--epochs 2 --samples 13 --batch-windows 4 --width 0.25 --seed 0 --threads 1)
cd "$root/training"

echo "== training data (the shipped model's scenes and seeds)"
[ -d "$work/ds" ] || "$glint" synth --parts zigzag --scenes 30 --seed 0 --out "$work/ds"
[ -f "$work/train.glmd" ] || "$glint" metric-data --dataset "$work/ds" --scenes 0-15 --seed 1 --poses mopr --out "$work/train.glmd"
[ -f "$work/val.glmd" ] || "$glint" metric-data --dataset "$work/ds" --scenes 16-21 --seed 2 --poses mopr --out "$work/val.glmd"
[ -f "$work/train_s.glmd" ] || "$glint" metric-data --dataset "$work/ds" --scenes 0-15 --seed 1 --variant single --poses mopr --out "$work/train_s.glmd"
[ -f "$work/val_s.glmd" ] || "$glint" metric-data --dataset "$work/ds" --scenes 16-21 --seed 2 --variant single --poses mopr --out "$work/val_s.glmd"

echo "== metrics: ours = the shipped model; baselines trained with its settings"
cp "$root/models/metric/metric_fp32.onnx" "$work/ours.onnx"
train() {  # name data val loss
  [ -f "$work/$1.onnx" ] && return 0
  "$py" -m glint_metric.train --data "$2" --val "$3" --loss "$4" "${train_opts[@]}" --out "$work/runs/$1"
  "$py" -m glint_metric.export onnx --checkpoint "$work/runs/$1/model.pt" --out "$work/$1.onnx"
}
train rince "$work/train.glmd" "$work/val.glmd" rince &
train triplet "$work/train.glmd" "$work/val.glmd" triplet &
wait
train ours-s "$work/train_s.glmd" "$work/val_s.glmd" wr
[ -f "$work/gpm.onnx" ] || "$py" -m glint_metric.export onnx --gpm --seed 0 --out "$work/gpm.onnx"

echo "== test totes (never trained on) and MoPR's candidates"
if [ ! -d "$work/test" ]; then
  "$glint" synth --parts zigzag --scenes "$scenes" --seed 7 --out "$work/test"
  "$glint" synth --parts zigzag --scenes "$dense" --seed 7 --out "$work/test" --first-scene-id 100 \
    --instances 20-24 --spawn-fraction 0.15
fi
[ -f "$work/best-elbo.csv" ] || "$glint" reason --dataset "$work/test" --out "$work/best-elbo.csv" \
  --candidates "$work/candidates"

echo "== votes"
vote() {  # name model mode
  [ -f "$work/$1.csv" ] || "$glint" vote --dataset "$work/test" --candidates "$work/candidates" \
    --metric "$work/$2.onnx" --vote-mode "$3" --out "$work/$1.csv" | tee "$work/$1.log"
}
vote vote-ours ours multi
vote vote-ours-s ours-s single
vote vote-rince rince multi
vote vote-triplet triplet multi
vote vote-gpm gpm multi

echo "== evaluation"
rows=(best-elbo vote-ours vote-ours-s vote-rince vote-triplet vote-gpm)
fractions=(0.1 0.05 0.02)
for r in "${rows[@]}"; do
  for f in "${fractions[@]}"; do
    "$glint" eval --dataset "$work/test" --results "$work/$r.csv" --correct-fraction "$f" --json \
      > "$work/eval_${r}_$f.json"
  done
done
"$py" - "$work" "${fractions[*]}" "${rows[@]}" <<'EOF'
import json, sys
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

work, fractions, rows = Path(sys.argv[1]), sys.argv[2].split(), sys.argv[3:]
names = {"best-elbo": "MoPR best Ẽ", "vote-ours": "vote: ours (WR-InfoNCE)", "vote-ours-s": "vote: Ours-s",
         "vote-rince": "vote: Ranking InfoNCE", "vote-triplet": "vote: triplet (PTL)", "vote-gpm": "vote: GPM"}
evf = {(r, f): json.loads((work / f"eval_{r}_{f}.json").read_text())["overall"] for r in rows for f in fractions}
ev = {r: evf[(r, fractions[0])] for r in rows}
head = "| selection | " + " | ".join(f"P / R % at {f} d" for f in fractions) + " | poses |"
lines = [head, "|---|" + "---|" * len(fractions) + "---|"]
for r in rows:
    cells = " | ".join(f"{evf[(r, f)]['precision']:.1f} / {evf[(r, f)]['recall']:.1f}" for f in fractions)
    lines.append(f"| {names[r]} | {cells} | {ev[r]['n_est']} |")
lines.append("")
lines.append("recall over instances ≥ 0.5 visible. Voting with our metric vs best Ẽ:")
for f in fractions:
    b, o = evf[("best-elbo", f)], evf[("vote-ours", f)]
    lines.append(f"- at {f} d: precision {o['precision'] - b['precision']:+.1f}, recall {o['recall'] - b['recall']:+.1f} points")
text = "\n".join(lines)
(work / "fig7.md").write_text(text + "\n")
print(text)
fig, axes = plt.subplots(1, len(fractions), figsize=(4 * len(fractions), 3.8), sharey=True)
x = range(len(rows))
for ax, f in zip(axes, fractions):
    ax.bar([i - 0.2 for i in x], [evf[(r, f)]["precision"] for r in rows], 0.4, label="precision")
    ax.bar([i + 0.2 for i in x], [evf[(r, f)]["recall"] for r in rows], 0.4, label="recall")
    ax.set_xticks(list(x), [names[r].replace("vote: ", "") for r in rows], rotation=30, ha="right")
    ax.set_title(f"ADD-S < {f} d")
axes[0].set_ylabel("%")
axes[0].legend(loc="lower left")
fig.suptitle("Fig. 7 on simulated totes: choosing among MoPR's candidates")
fig.tight_layout()
fig.savefig(work / "fig7.png", dpi=120)
print(work / "fig7.png")
EOF
