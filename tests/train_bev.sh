#!/usr/bin/env bash
# reference/train.py on a tiny SynRoad set (BEVHeight smoke config): losses finite and falling on an
# overfit of 2 frames; two runs with the same seed (one with
# no frame cache, --cache-mb 0) give identical losses; 2 steps + resume 2 steps ==
# 4 steps; the validation AP is logged; the checkpoint exports and `pro3d detect` reproduces the
# reference's validation KITTI lines; BEVHeight w/ scene prior (--prior) trains, exports and runs in
# the engine with its prior (== the reference's validation lines); --grouping function == --set of
# its tasks and radii, and runs in the engine; bad inputs stop with one line and exit 2.
set -u
CLI=${P3D_CLI:?P3D_CLI not set}
SRC=${P3D_SOURCE_DIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
export PYTHONPATH="$SRC/reference"
PY=/usr/bin/python3
train() { nice -n 10 $PY "$SRC/reference/train.py" --config bev_smoke --val-split '' -q "$@"; }

"$CLI" synth --out "$T/d" --cameras 1 --frames 3 --seed 5 --size 320x180 --val 0.34 -q >/dev/null || fail "synth"

# steps.py LOG: the per-step records as "step loss hm bbox" lines (full precision)
steps() { $PY -c 'import json,sys
for l in open(sys.argv[1]):
    r = json.loads(l)
    if "step" in r: print(r["step"], repr(r["loss"]), repr(r["hm"]), repr(r["bbox"]))' "$1"; }

# 1. overfit 2 frames, no augmentation, explicit lr 1e-3
train --data "$T/d" --out "$T/ov" --epochs 16 --no-aug --lr 1e-3 || fail "overfit run"
steps "$T/ov/log.jsonl" > "$T/ov.txt"
$PY - "$T/ov.txt" <<'PY' || fail "overfit losses"
import math, sys
rows = [list(map(float, l.split())) for l in open(sys.argv[1])]
assert len(rows) == 16, f"{len(rows)} steps logged, expected 16"
loss = [r[1] for r in rows]
assert all(math.isfinite(v) for r in rows for v in r), "non-finite loss"
first, last = sum(loss[:4]) / 4, sum(loss[-4:]) / 4
assert last < first / 3, f"loss did not fall enough: first {first:.1f}, last {last:.1f}"
assert rows[-1][3] < rows[0][3], f"bbox loss did not fall: {rows[0][3]} -> {rows[-1][3]}"
PY

# 2. determinism (with augmentation on) and 3. resume
train --data "$T/d" --out "$T/a" --epochs 4 --val-split val --val-every 4 --eval-cli "$CLI" || fail "run a"
train --data "$T/d" --out "$T/b" --epochs 4 --cache-mb 0 || fail "run b"  # no frame cache: the same run
train --data "$T/d" --out "$T/c" --epochs 4 --max-steps 2 || fail "run c (first half)"
train --data "$T/d" --out "$T/c" --epochs 4 --resume "$T/c/last.pt" || fail "run c (resumed)"
steps "$T/a/log.jsonl" > "$T/a.txt"; steps "$T/b/log.jsonl" > "$T/b.txt"; steps "$T/c/log.jsonl" > "$T/c.txt"
[ "$(wc -l < "$T/a.txt")" -eq 4 ] || fail "run a logged $(wc -l < "$T/a.txt") steps, expected 4"
cmp -s "$T/a.txt" "$T/b.txt" || fail "same seed (one without the frame cache), different losses: $(paste -d'|' "$T/a.txt" "$T/b.txt" | head -2)"
cmp -s "$T/a.txt" "$T/c.txt" || fail "resume differs: $(paste -d'|' "$T/a.txt" "$T/c.txt" | tail -2)"
train --data "$T/d" --out "$T/e" --epochs 2 --seed 1 || fail "run e"
steps "$T/e/log.jsonl" > "$T/e.txt"
[ "$(head -1 "$T/e.txt")" = "$(head -1 "$T/a.txt")" ] && fail "other seed, same first loss"
grep -q '"val_ap": [0-9]' "$T/a/log.jsonl" || fail "no validation AP in the log"
[ -f "$T/a/best.pt" ] || fail "no best.pt"

# match_lines REF ENGINE: the engine's KITTI lines reproduce the reference's
match_lines() {
    $PY - "$1" "$2" <<'PY'
import sys
exp = [l.split() for l in open(sys.argv[1]) if l.strip()]
got = [l.split() for l in open(sys.argv[2]) if l.strip()]
assert exp, "the reference wrote no line (nothing to compare)"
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
}

# 4. export + engine on the validation frame: the KITTI lines of the reference validation pass
$PY "$SRC/reference/export.py" --ckpt "$T/a/last.pt" --config "$(cat "$T/a/model_config.json")" \
    --preprocess "$(cat "$T/a/preprocess.json")" --out "$T/a/w.safetensors" >/dev/null || fail "export"
"$CLI" detect --weights "$T/a/w.safetensors" --image "$T/d/image/000002.jpg" \
    --calib "$T/d/calib/camera_intrinsic/000002.json,$T/d/calib/virtuallidar_to_camera/000002.json" \
    --out "$T/det" --threads 2 -q >/dev/null 2>&1 || fail "pro3d detect"
match_lines "$T/a/val_004/000002.txt" "$T/det/000002.txt" || fail "engine vs reference lines"

# 5. BEVHeight w/ scene prior: --prior sets use_prior (6-channel stem); 5 steps train, the run
# exports, and `pro3d detect --prior` (the val frame's camera and time of day) reproduces its
# validation lines
PRIOR="$T/d/background/cam{camera:02d}_{tod}.png"
train --data "$T/d" --out "$T/pr" --epochs 5 --max-steps 5 --prior "$PRIOR" --val-split val --val-every 5 \
    || fail "prior run"
$PY -c 'import json,sys; c=json.load(open(sys.argv[1])); assert c["use_prior"] is True, c' "$T/pr/model_config.json" \
    || fail "--prior did not set use_prior"
$PY - "$T/pr/log.jsonl" <<'PY' || fail "prior run losses"
import json, math, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
steps = [r for r in rows if "step" in r]
assert len(steps) == 5 and all(math.isfinite(r["loss"]) for r in steps), steps
PY
$PY "$SRC/reference/export.py" --ckpt "$T/pr/last.pt" --config "$(cat "$T/pr/model_config.json")" \
    --preprocess "$(cat "$T/pr/preprocess.json")" --out "$T/pr/w.safetensors" >/dev/null || fail "prior export"
night=$($PY -c 'import json,sys; print("night" if [f for f in json.load(open(sys.argv[1])) if "000002" in f["image_path"]][0]["night"] else "day")' "$T/d/data_info.json")
VCAL="$T/d/calib/camera_intrinsic/000002.json,$T/d/calib/virtuallidar_to_camera/000002.json"
"$CLI" detect --weights "$T/pr/w.safetensors" --image "$T/d/image/000002.jpg" --calib "$VCAL" \
    --prior "$T/d/background/cam00_$night.png" --out "$T/prdet" --threads 2 -q >/dev/null 2>&1 || fail "pro3d detect --prior"
match_lines "$T/pr/val_005/000002.txt" "$T/prdet/000002.txt" || fail "engine vs reference lines (scene prior)"

# 6. --grouping function: exactly the config the same tasks and radii through --set give; the
# engine runs it
FT='{"tasks": [["car", "truck", "construction_vehicle", "bus", "trailer", "barrier"], ["motorcycle", "bicycle"], ["pedestrian", "traffic_cone"]], "min_radius": [4, 0.85, 0.175]}'
train --data "$T/d" --out "$T/gf" --epochs 1 --max-steps 1 --grouping function || fail "grouping function run"
train --data "$T/d" --out "$T/gs" --epochs 1 --max-steps 1 --set "$FT" || fail "grouping --set run"
cmp -s "$T/gf/model_config.json" "$T/gs/model_config.json" || fail "--grouping function != --set: $(cat "$T/gf/model_config.json")"
$PY -c 'import json,sys; c=json.load(open(sys.argv[1])); assert len(c["tasks"]) == 3 and c["min_radius"] == [4, 0.85, 0.175], c' \
    "$T/gf/model_config.json" || fail "--grouping function tasks"
$PY "$SRC/reference/export.py" --ckpt "$T/gf/last.pt" --config "$(cat "$T/gf/model_config.json")" \
    --preprocess "$(cat "$T/gf/preprocess.json")" --out "$T/gf/w.safetensors" >/dev/null || fail "grouping export"
"$CLI" detect --weights "$T/gf/w.safetensors" --image "$T/d/image/000002.jpg" --calib "$VCAL" --out "$T/gfdet" -q \
    >/dev/null 2>&1 || fail "pro3d detect (grouping function)"
[ -f "$T/gfdet/000002.json" ] || fail "grouping function: no detect output"

# 7. bad inputs: one line, exit 2
bad() {  # bad NAME PATTERN ARGS...
  local name=$1 pat=$2; shift 2
  local o rc
  o=$(train "$@" 2>&1); rc=$?
  [ $rc -eq 2 ] && [ "$(printf '%s\n' "$o" | wc -l)" -eq 1 ] && printf '%s' "$o" | grep -q -- "$pat" \
    || fail "$name (rc $rc): $o"
}
cp -r "$T/d" "$T/noimg"; rm "$T/noimg/image/000001.jpg"
cp -r "$T/d" "$T/cls"; sed -i 's/"type":"Car"/"type":"Spaceship"/' "$T/cls/label/camera/000000.json"
cp -r "$T/d" "$T/empty"; echo '{"train": [], "val": ["000002"]}' > "$T/empty/single-infrastructure-split-data.json"
cp -r "$T/d" "$T/badjs"; echo '[{"type": ' > "$T/badjs/label/camera/000001.json"
bad "missing folder" "dataset folder not found" --data "$T/none" --out "$T/x"
bad "missing image" "000001.jpg: image missing" --data "$T/noimg" --out "$T/x"
bad "unknown class" "class 'spaceship' is not in the class map" --data "$T/cls" --out "$T/x"
bad "empty split" "split 'train' is empty" --data "$T/empty" --out "$T/x"
bad "bad label json" "000001.json: label file is not valid JSON" --data "$T/badjs" --out "$T/x"
bad "batch 1" "--batch must be >= 2" --data "$T/d" --out "$T/x" --batch 1
bad "negative cache" "--cache-mb must be >= 0" --data "$T/d" --out "$T/x" --cache-mb -1
bad "bad --set" "--set" --data "$T/d" --out "$T/x" --set '{"final_h": '
bad "unknown key" "unknown config key" --data "$T/d" --out "$T/x" --set '{"nope": 1}'
bad "missing resume" "checkpoint not found" --data "$T/d" --out "$T/x" --resume "$T/none.pt"
bad "bev --no-prior" "--fusion and --no-prior are Pro3D options" --data "$T/d" --out "$T/x" --no-prior
bad "bev prior missing" "scene prior not found" --data "$T/d" --out "$T/x" --prior "$T/nowhere/cam{camera}.png"

if [ $fails -eq 0 ]; then echo "train_bev: all checks passed"; exit 0; fi
echo "train_bev: $fails checks failed"; exit 1
