#!/usr/bin/env bash
# reference/train.py --config dino_tiny (2D detector) on a tiny SynRoad set: the losses at step 1
# are as training.md §7.3 predicts (loss_ce ~ 1.1 with the -log(99) prior), finite and falling on
# an overfit of 2 frames; same seed -> identical losses (DN noise included); 2 steps + resume ==
# 4 steps; a validation 2D AP (`pro3d eval`) per epoch; the exported checkpoint run by
# `pro3d detect2d` gives the reference's detections; bad inputs (a label class outside the class
# map, a missing image or frame, an empty split, ...) -> one line, exit 2.
set -u
CLI=${P3D_CLI:?P3D_CLI not set}
SRC=${P3D_SOURCE_DIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
export PYTHONPATH="$SRC/reference"
PY=/usr/bin/python3
train() { nice -n 10 $PY "$SRC/reference/train.py" --config dino_tiny -q "$@"; }
"$CLI" synth --out "$T/d" --cameras 1 --frames 3 --seed 5 --size 320x180 --val 0.34 -q >/dev/null || fail "synth"
steps() { $PY -c 'import json,sys
for l in open(sys.argv[1]):
    r = json.loads(l)
    if "step" in r: print(r["step"], repr(r["loss"]), repr(r["ce"]), repr(r["bbox"]), repr(r["ce_dn"]))' "$1"; }

train --data "$T/d" --out "$T/ov" --epochs 12 --no-aug || fail "overfit run"
steps "$T/ov/log.jsonl" > "$T/ov.txt"
$PY - "$T/ov.txt" <<'PY' || fail "overfit losses"
import math, sys
rows = [list(map(float, l.split())) for l in open(sys.argv[1])]
assert len(rows) == 12, f"{len(rows)} steps, expected 12"
assert all(math.isfinite(v) for r in rows for v in r), "non-finite loss"
assert 0.5 < rows[0][2] < 2.0, f"step-1 loss_ce {rows[0][2]} (expected ~1.1)"
loss = [r[1] for r in rows]
assert sum(loss[-3:]) < 0.9 * sum(loss[:3]), f"loss did not fall: {loss}"
PY
train --data "$T/d" --out "$T/a" --epochs 4 --eval-cli "$CLI" || fail "run a"
$PY -c 'import json,math,sys
v = [json.loads(l) for l in open(sys.argv[1]) if "val_ap" in l]
assert len(v) == 4 and all(math.isfinite(e["val_ap"]) and 0 <= e["val_ap"] <= 100 for e in v), v' "$T/a/log.jsonl" && [ -f "$T/a/best.pt" ] && [ -f "$T/a/val_004/metrics.json" ] || fail "validation AP per epoch"
train --data "$T/d" --out "$T/b" --epochs 4 || fail "run b"
train --data "$T/d" --out "$T/c" --epochs 4 --max-steps 2 || fail "run c"
train --data "$T/d" --out "$T/c" --epochs 4 --resume "$T/c/last.pt" || fail "run c resumed"
steps "$T/a/log.jsonl" > "$T/a.txt"; steps "$T/b/log.jsonl" > "$T/b.txt"; steps "$T/c/log.jsonl" > "$T/c.txt"
[ "$(wc -l < "$T/a.txt")" -eq 4 ] || fail "run a: $(wc -l < "$T/a.txt") steps"
cmp -s "$T/a.txt" "$T/b.txt" || fail "same seed, different losses"
cmp -s "$T/a.txt" "$T/c.txt" || fail "resume differs: $(paste -d'|' "$T/a.txt" "$T/c.txt" | tail -2)"
# export + engine: pro3d detect2d on a frame == the reference model + post_process
$PY "$SRC/reference/export.py" --dino "$T/a/dino.pth" --config "$(cat "$T/a/model_config.json")" \
    --out "$T/a/w.safetensors" >/dev/null || fail "export"
"$CLI" detect2d --weights "$T/a/w.safetensors" --image "$T/d/image/000002.jpg" --out "$T/det.json" --threads 2 \
    >/dev/null 2>&1 || fail "pro3d detect2d"
$PY "$SRC/tests/train/dino_engine_check.py" "$T/a/dino.pth" "$T/a/model_config.json" "$T/d/image/000002.jpg" \
    "$T/det.json" >/dev/null || fail "engine vs reference detections"
# bad inputs: one line naming the file and the problem, exit 2, no traceback
bad() {  # bad NAME PATTERN ARGS...
  local name=$1 pat=$2; shift 2
  local o rc
  o=$(train "$@" 2>&1); rc=$?
  [ $rc -eq 2 ] && [ "$(printf '%s\n' "$o" | wc -l)" -eq 1 ] && printf '%s' "$o" | grep -q -- "$pat" \
    || fail "$name (rc $rc): $o"
}
cp -r "$T/d" "$T/cls"; sed -i 's/"type":"Car"/"type":"Spaceship"/' "$T/cls/label/camera/000000.json"
cp -r "$T/d" "$T/noimg"; rm "$T/noimg/image/000001.jpg"
cp -r "$T/d" "$T/noframe"; echo '{"train": ["000000", "000001", "000009"], "val": ["000002"]}' \
    > "$T/noframe/single-infrastructure-split-data.json"
cp -r "$T/d" "$T/empty"; echo '{"train": [], "val": ["000002"]}' > "$T/empty/single-infrastructure-split-data.json"
cp -r "$T/d" "$T/emptyval"; echo '{"train": ["000000", "000001"], "val": []}' \
    > "$T/emptyval/single-infrastructure-split-data.json"
bad "unknown class" "000000.json: class 'spaceship' is not in the class map" --data "$T/cls" --out "$T/x"
bad "missing image" "000001.jpg: image missing" --data "$T/noimg" --out "$T/x"
bad "missing frame" "frame '000009' of split 'train' is not listed" --data "$T/noframe" --out "$T/x"
bad "empty split" "split 'train' is empty" --data "$T/empty" --out "$T/x"
bad "empty val split" "split 'val' is empty" --data "$T/emptyval" --out "$T/x"
bad "batch > split" "fewer than the global batch" --data "$T/d" --out "$T/x" --batch 4
bad "not a checkpoint" "not a checkpoint" --data "$T/d" --out "$T/x" --resume "$T/d/data_info.json"
bad "missing eval cli" "--eval-cli is not an executable file" --data "$T/d" --out "$T/x" --epochs 1 --eval-cli "$T/none"
if [ $fails -eq 0 ]; then echo "train_dino: all checks passed"; exit 0; fi
echo "train_dino: $fails checks failed"; exit 1
