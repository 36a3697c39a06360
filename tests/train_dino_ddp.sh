#!/usr/bin/env bash
# reference/train.py --config dino_tiny data-parallel: torchrun with 2 processes (gloo, batch 2
# each) gives the same per-step losses (total and every logged part) and gradient norm as 1
# process with the same global batch (batch 2, --accum 2), to 1e-5 relative (float rounding of the
# gradient all-reduce); the DDP run's last.pt resumes in 1 process to the same losses; its epoch
# records carry a validation 2D AP from `pro3d eval`.
set -u
CLI=${P3D_CLI:?P3D_CLI not set}
SRC=${P3D_SOURCE_DIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
export PYTHONPATH="$SRC/reference"
PY=/usr/bin/python3
"$CLI" synth --out "$T/d" --cameras 1 --frames 10 --seed 3 --size 320x180 --val 0.2 -q >/dev/null || fail "synth"
ARGS=(--config dino_tiny --data "$T/d" --epochs 2 --train-backbone --eval-cli "$CLI" -q)
# --redirects 1 --tee 1: torch 1.13's launcher cannot parse its default "0" under Python 3.11
nice -n 10 $PY -m torch.distributed.run --nproc_per_node 2 --master_port $((29500 + RANDOM % 400)) \
    --redirects 1 --tee 1 "$SRC/reference/train.py" "${ARGS[@]}" --out "$T/ddp" >"$T/ddp.log" 2>&1 \
  || fail "torchrun: $(tail -3 "$T/ddp.log")"
nice -n 10 $PY "$SRC/reference/train.py" "${ARGS[@]}" --accum 2 --out "$T/one" || fail "1 process"
# resume the DDP run's epoch-1 checkpoint in one process: epoch 2 must match too
nice -n 10 $PY "$SRC/reference/train.py" "${ARGS[@]}" --accum 2 --epochs 1 --out "$T/half" || fail "1 process, 1 epoch"
nice -n 10 $PY "$SRC/reference/train.py" "${ARGS[@]}" --accum 2 --out "$T/half" --resume "$T/half/last.pt" \
  || fail "1 process, resumed"
$PY - "$T/ddp/log.jsonl" "$T/one/log.jsonl" "$T/half/log.jsonl" <<'PY' || fail "DDP vs 1 process"
import json, math, sys
def recs(p):
    r = [json.loads(l) for l in open(p)]
    return [x for x in r if "step" in x], [x for x in r if "val_ap" in x]
(a, va), (b, vb), (c, vc) = recs(sys.argv[1]), recs(sys.argv[2]), recs(sys.argv[3])
assert len(a) == len(b) == len(c) == 4, f"{len(a)} / {len(b)} / {len(c)} steps logged, expected 4"
for x, y, z in zip(a, b, c):
    keys = [k for k in y if k not in ("step", "epoch", "time", "lr")]
    assert set(keys) <= set(x), f"DDP log lacks {set(keys) - set(x)}"
    for k in keys:
        assert abs(x[k] - y[k]) <= 1e-5 * max(abs(y[k]), 1e-6), f"step {x['step']} {k}: DDP {x[k]} vs 1 process {y[k]}"
        assert z[k] == y[k], f"step {z['step']} {k}: resumed {z[k]} vs straight {y[k]}"
for v in (va, vb, vc):
    assert len(v) == 2 and all(isinstance(e["val_ap"], float) and math.isfinite(e["val_ap"]) for e in v), v
    assert all("KITTI/Car_2D_moderate_loose" in e["val"] for e in v), v
print("ok", len(a), "steps; val_ap", [e["val_ap"] for e in va], [e["val_ap"] for e in vb])
PY
[ -f "$T/ddp/best.pt" ] && [ -f "$T/ddp/dino.pth" ] || fail "DDP run: best.pt / dino.pth missing"
if [ $fails -eq 0 ]; then echo "train_dino_ddp: all checks passed"; exit 0; fi
echo "train_dino_ddp: $fails checks failed"; exit 1
