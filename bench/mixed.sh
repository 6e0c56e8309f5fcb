#!/usr/bin/env bash
# MoPR on mixed totes (issue #14 item 4; a benchmark, not a test): totes holding 2 or 3
# library part types (masks carry no class; MoPR tries every part's hypotheses and keeps the
# part whose best candidate has the highest Ẽ), `glint eval` for ADD-S precision / recall,
# and the part-identification accuracy: each estimate is assigned the GT instance of the same
# image whose centre is nearest (within half the larger diameter), and counts as identified
# when the obj_ids agree.
#
#   cargo build --release --bin glint
#   bash bench/mixed.sh OUT_DIR [TOTES_PER_COMBINATION] [SEED]
#
# Defaults: 4 totes of each of 6 combinations (24 totes), seed 2000.
set -euo pipefail
out=${1:?usage: bench/mixed.sh OUT_DIR [TOTES_PER_COMBINATION] [SEED]}
per=${2:-4}
seed=${3:-2000}
glint=${GLINT:-target/release/glint}
ds="$out/totes"
mkdir -p "$out"
combos=(zigzag,gear screw,hex_nut eye_bolt,tube_fitting din_connector,washer zigzag,screw,gear hex_nut,dsub_connector,eye_bolt)
if [ ! -d "$ds/test" ]; then
  id=0
  for c in "${combos[@]}"; do
    "$glint" synth --parts "$c" --mixed --scenes "$per" --seed $((seed + id)) \
      --first-scene-id "$id" --out "$ds" | tail -1
    id=$((id + per))
  done
fi
"$glint" reason --dataset "$ds" --out "$out/results.csv" | tee "$out/timing.txt"
"$glint" eval --dataset "$ds" --results "$out/results.csv" | tail -n +1
python3 - "$ds" "$out/results.csv" <<'PY'
import csv, json, os, sys, math
ds, res = sys.argv[1:3]
diam = {int(k): v["diameter"] for k, v in json.load(open(os.path.join(ds, "models", "models_info.json"))).items()}
gt = {}
split = os.path.join(ds, "test")
for s in sorted(os.listdir(split)):
    for im, lst in json.load(open(os.path.join(split, s, "scene_gt.json"))).items():
        gt[(int(s), int(im))] = [(g["obj_id"], g["cam_t_m2c"]) for g in lst]
ok = assigned = unassigned = 0
for r in csv.DictReader(open(res)):
    t = [float(x) for x in r["t"].split()]
    obj = int(r["obj_id"])
    best = None
    for g_obj, g_t in gt[(int(r["scene_id"]), int(r["im_id"]))]:
        d = math.dist(t, g_t)
        if best is None or d < best[0]:
            best = (d, g_obj)
    if best and best[0] < 0.5 * max(diam.values()):
        assigned += 1
        ok += best[1] == obj
    else:
        unassigned += 1
print(f"part identification: {ok} of {assigned} estimates name their nearest GT instance's part "
      f"({100.0 * ok / max(assigned, 1):.1f} %); {unassigned} estimates near no GT instance")
PY
