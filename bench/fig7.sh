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
# scenes 0-15 train, 16-21 validation, seed 0); the baselines are trained with the same
# settings on the same windows (Ours-s on the single-object crops of the same scenes). The
# test totes (FIG7_SCENES, default 8, seed 7) are never trained on; LC depth, predicted masks.
# Writes WORK_DIR/fig7.md (the README table) and WORK_DIR/fig7.png (the bar chart).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
work="$(mkdir -p "${1:-/tmp/glint-fig7}" && cd "${1:-/tmp/glint-fig7}" && pwd)"
glint="${GLINT:-$root/target/release/glint}"
py="$("$root/training/setup_venv.sh")"
ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$("$root/training/ort_lib_path.sh")}"
export ORT_DYLIB_PATH
scenes="${FIG7_SCENES:-8}"
train_opts=(--epochs 2 --samples 13 --batch-windows 4 --width 0.25 --seed 0 --threads 1)
cd "$root/training"

echo "== training data (the shipped model's scenes and seeds)"
[ -d "$work/ds" ] || "$glint" synth --parts zigzag --scenes 30 --seed 0 --out "$work/ds"
[ -f "$work/train.glmd" ] || "$glint" metric-data --dataset "$work/ds" --scenes 0-15 --seed 1 --out "$work/train.glmd"
[ -f "$work/val.glmd" ] || "$glint" metric-data --dataset "$work/ds" --scenes 16-21 --seed 2 --out "$work/val.glmd"
[ -f "$work/train_s.glmd" ] || "$glint" metric-data --dataset "$work/ds" --scenes 0-15 --seed 1 --variant single --out "$work/train_s.glmd"
[ -f "$work/val_s.glmd" ] || "$glint" metric-data --dataset "$work/ds" --scenes 16-21 --seed 2 --variant single --out "$work/val_s.glmd"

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
[ -d "$work/test" ] || "$glint" synth --parts zigzag --scenes "$scenes" --seed 7 --out "$work/test"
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
for r in "${rows[@]}"; do
  "$glint" eval --dataset "$work/test" --results "$work/$r.csv" --json > "$work/eval_$r.json"
done
"$py" - "$work" "${rows[@]}" <<'EOF'
import json, sys
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

work, rows = Path(sys.argv[1]), sys.argv[2:]
names = {"best-elbo": "MoPR best Ẽ", "vote-ours": "vote: ours (WR-InfoNCE)", "vote-ours-s": "vote: Ours-s",
         "vote-rince": "vote: Ranking InfoNCE", "vote-triplet": "vote: triplet (PTL)", "vote-gpm": "vote: GPM"}
ev = {r: json.loads((work / f"eval_{r}.json").read_text())["overall"] for r in rows}
lines = ["| selection | precision % | recall % (≥ 0.5 visible) | poses |", "|---|---|---|---|"]
for r in rows:
    o = ev[r]
    lines.append(f"| {names[r]} | {o['precision']:.1f} | {o['recall']:.1f} | {o['n_est']} |")
b, o = ev["best-elbo"], ev["vote-ours"]
lines.append("")
lines.append(f"voting with our metric vs best Ẽ: precision {o['precision'] - b['precision']:+.1f}, "
             f"recall {o['recall'] - b['recall']:+.1f} points")
text = "\n".join(lines)
(work / "fig7.md").write_text(text + "\n")
print(text)
fig, ax = plt.subplots(figsize=(8, 3.6))
x = range(len(rows))
ax.bar([i - 0.2 for i in x], [ev[r]["precision"] for r in rows], 0.4, label="precision")
ax.bar([i + 0.2 for i in x], [ev[r]["recall"] for r in rows], 0.4, label="recall")
ax.set_xticks(list(x), [names[r].replace("vote: ", "") for r in rows], rotation=20, ha="right")
lo = min(min(ev[r]["precision"], ev[r]["recall"]) for r in rows)
ax.set_ylim(max(0, lo - 10), 100)
ax.set_ylabel("ADD-S (0.1 d) %")
ax.set_title("Fig. 7 on simulated totes: choosing among MoPR's candidates")
ax.legend(loc="lower right")
fig.tight_layout()
fig.savefig(work / "fig7.png", dpi=120)
print(work / "fig7.png")
EOF
