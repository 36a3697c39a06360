#!/usr/bin/env bash
# reference/train.py data-parallel: torchrun with 2 processes (gloo, batch 2 each) gives the same
# per-step losses as 1 process with the same global batch (batch 2, --accum 2), to 1e-5.
set -u
CLI=${P3D_CLI:?P3D_CLI not set}
SRC=${P3D_SOURCE_DIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
export PYTHONPATH="$SRC/reference"
PY=/usr/bin/python3
"$CLI" synth --out "$T/d" --cameras 1 --frames 8 --seed 3 --size 320x180 --val 0.5 -q >/dev/null || fail "synth"
ARGS=(--config bev_smoke --data "$T/d" --epochs 2 --val-split '' -q)
# --redirects 1 --tee 1: torch 1.13's launcher cannot parse its default "0" under Python 3.11
nice -n 10 $PY -m torch.distributed.run --nproc_per_node 2 --master_port $((29500 + RANDOM % 400)) \
    --redirects 1 --tee 1 "$SRC/reference/train.py" "${ARGS[@]}" --out "$T/ddp" >"$T/ddp.log" 2>&1 \
  || fail "torchrun: $(tail -3 "$T/ddp.log")"
nice -n 10 $PY "$SRC/reference/train.py" "${ARGS[@]}" --accum 2 --out "$T/one" || fail "1 process"
$PY - "$T/ddp/log.jsonl" "$T/one/log.jsonl" <<'PY' || fail "DDP vs 1 process"
import json, sys
def steps(p):
    return [json.loads(l) for l in open(p) if '"step"' in l]
a, b = steps(sys.argv[1]), steps(sys.argv[2])
assert len(a) == len(b) == 2, f"{len(a)} / {len(b)} steps logged, expected 2"
for x, y in zip(a, b):
    for k in ("loss", "hm", "bbox", "grad_norm"):
        assert abs(x[k] - y[k]) <= 1e-5 * abs(y[k]), f"step {x['step']} {k}: {x[k]} vs {y[k]}"
PY
if [ $fails -eq 0 ]; then echo "train_ddp: all checks passed"; exit 0; fi
echo "train_ddp: $fails checks failed"; exit 1
