#!/usr/bin/env bash
# reference/train.py, Pro3D smoke config on a tiny SynRoad set: joint fusion with the scene prior and
# jittered GT prompts, functionality grouping (finite, falling losses; validation AP logged), the
# checkpoint exports and `pro3d detect --prompts --prior` reproduces the reference's validation
# lines; per-prompt fusion without a prior and appearance grouping run; a prior template that names
# no file and a use_prior run without --prior stop with one line, exit 2.
set -u
CLI=${P3D_CLI:?P3D_CLI not set}
SRC=${P3D_SOURCE_DIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
export PYTHONPATH="$SRC/reference"
PY=/usr/bin/python3
train() { nice -n 10 $PY "$SRC/reference/train.py" --config pro3d_smoke -q "$@"; }
steps() { $PY -c 'import json,sys
for l in open(sys.argv[1]):
    r = json.loads(l)
    if "step" in r: print(r["step"], repr(r["loss"]), repr(r["hm"]), repr(r["bbox"]))' "$1"; }

"$CLI" synth --out "$T/d" --cameras 1 --frames 3 --seed 5 --size 320x180 --val 0.34 -q >/dev/null || fail "synth"
PRIOR="$T/d/background/cam{camera:02d}_{tod}.png"

train --data "$T/d" --out "$T/j" --epochs 8 --lr 1e-3 --prior "$PRIOR" --val-every 8 --eval-cli "$CLI" || fail "joint run"
steps "$T/j/log.jsonl" > "$T/j.txt"
$PY - "$T/j.txt" <<'PY' || fail "joint losses"
import math, sys
rows = [list(map(float, l.split())) for l in open(sys.argv[1])]
assert len(rows) == 8, f"{len(rows)} steps logged, expected 8"
assert all(math.isfinite(v) for r in rows for v in r), "non-finite loss"
loss = [r[1] for r in rows]
assert sum(loss[-2:]) < 0.8 * sum(loss[:2]), f"loss did not fall: {loss}"
PY
grep -q '"val_ap": [0-9]' "$T/j/log.jsonl" || fail "no validation AP"

# export + engine with the GT prompts of the validation frame and the prior
$PY "$SRC/reference/export.py" --pro3d "$T/j/last.pt" --config "$(cat "$T/j/model_config.json")" \
    --preprocess "$(cat "$T/j/preprocess.json")" --out "$T/j/w.safetensors" >/dev/null || fail "export"
$PY - "$T/d/label/camera/000002.json" "$T/prompts.json" <<'PY' || fail "prompt file"
import json, sys
objs = json.load(open(sys.argv[1]))
dets = [{"box": [o["2d_box"][k] for k in ("xmin", "ymin", "xmax", "ymax")], "class_name": o["type"].lower(),
         "score": 1.0} for o in objs]
json.dump({"detections": dets}, open(sys.argv[2], "w"))
PY
night=$($PY -c 'import json,sys; print("night" if [f for f in json.load(open(sys.argv[1])) if "000002" in f["image_path"]][0]["night"] else "day")' "$T/d/data_info.json")
"$CLI" detect --weights "$T/j/w.safetensors" --image "$T/d/image/000002.jpg" \
    --calib "$T/d/calib/camera_intrinsic/000002.json,$T/d/calib/virtuallidar_to_camera/000002.json" \
    --prompts "$T/prompts.json" --prior "$T/d/background/cam00_$night.png" --out "$T/det" --threads 2 -q \
    >/dev/null 2>&1 || fail "pro3d detect"
$PY - "$T/j/val_008/000002.txt" "$T/det/000002.txt" <<'PY' || fail "engine vs reference lines"
import sys
exp = [l.split()[:16] for l in open(sys.argv[1]) if l.strip()]
got = [l.split()[:16] for l in open(sys.argv[2]) if l.strip()]
assert len(got) == len(exp), f"{len(got)} lines, expected {len(exp)}"

def same(g, e):
    if g[:3] != e[:3]:
        return False
    for c in range(3, 16):
        a, b = float(g[c]), float(e[c])
        if abs(a - b) > (0.05 if 4 <= c <= 7 else 2e-3) + 1e-3 * abs(b):
            return False
    return True

# Cells the BEV features never reach have identical head outputs, so many boxes share a score and
# top-k / NMS may keep a different subset of them: lines with a unique score must have a twin, tied
# scores must come in the same numbers.
from collections import Counter
ce, cg = Counter(e[15] for e in exp), Counter(g[15] for g in got)
assert ce == cg, f"score multiset differs: {sorted((ce - cg).items())[:3]} vs {sorted((cg - ce).items())[:3]}"
uniq = [e for e in exp if ce[e[15]] == 1]
assert len(uniq) >= 1, "no line with a unique score to compare"
free = list(range(len(got)))
for e in uniq:
    j = next((j for j in free if same(got[j], e)), None)
    assert j is not None, f"reference line has no engine twin: {' '.join(e)}"
    free.remove(j)
PY

# per-prompt fusion without the prior; appearance grouping
train --data "$T/d" --out "$T/p" --epochs 2 --max-steps 3 --fusion per_prompt --no-prior --val-split '' \
  || fail "per-prompt run"
[ "$(steps "$T/p/log.jsonl" | wc -l)" -eq 3 ] || fail "per-prompt: expected 3 steps"
train --data "$T/d" --out "$T/g" --epochs 1 --grouping appearance --prior "$PRIOR" --val-split '' || fail "appearance run"

o=$(train --data "$T/d" --out "$T/x" --prior "$T/nowhere/cam{camera}.png" --val-split '' 2>&1); rc=$?
[ $rc -eq 2 ] && [ "$(printf '%s\n' "$o" | wc -l)" -eq 1 ] && printf '%s' "$o" | grep -q "scene prior not found" \
  || fail "missing prior ($rc): $o"
o=$(train --data "$T/d" --out "$T/x" --prior "$T/cam{cam}.png" --val-split '' 2>&1); rc=$?
[ $rc -eq 2 ] && [ "$(printf '%s\n' "$o" | wc -l)" -eq 1 ] && printf '%s' "$o" | grep -q "bad template" \
  || fail "bad prior template ($rc): $o"
o=$(train --data "$T/d" --out "$T/x" --val-split '' 2>&1); rc=$?
[ $rc -eq 2 ] && printf '%s' "$o" | grep -q -- "--prior: the model uses a scene prior" || fail "no --prior ($rc): $o"

if [ $fails -eq 0 ]; then echo "train_pro3d: all checks passed"; exit 0; fi
echo "train_pro3d: $fails checks failed"; exit 1
