#!/usr/bin/env bash
# Durable outputs and weights updates on the tiny BEVHeight of tests/bevgeom/make_detect_case.py
# (docs/reliability.md "Durable outputs", "Weights updates"):
# 1. a --list run of 20 frames killed with SIGKILL part-way, then restarted with --resume: it skips
#    the frames already complete and its outputs are byte-identical to an uninterrupted run's;
#    every output file visible after the kill is complete;
# 2. a --video run while the weights file is overwritten in place, truncated and then replaced
#    by a rename of a different model over it: no crash, and every line equals the old weights'.
set -euo pipefail
CLI=${P3D_CLI:?}
SRC=${P3D_SOURCE_DIR:-.}
T=$(mktemp -d)
pid=
trap '[ -n "$pid" ] && kill -KILL $pid 2>/dev/null; rm -rf "$T"' EXIT
PY=/usr/bin/python3
export PYTHONPATH="$SRC/reference${PYTHONPATH:+:$PYTHONPATH}"
H="$SRC/tests/stream/stream_case.py"
$PY "$SRC/tests/bevgeom/make_detect_case.py" "$T" >/dev/null
CAL="$T/intr.json,$T/l2c.json"
W="$T/tiny.safetensors"
count() { find "$1" -maxdepth 1 -name 'f*.json' 2>/dev/null | wc -l; }

# 1. kill -9 part-way, --resume
$PY "$H" video "$T/000042.png" "$T/v.avi" 20
$PY "$H" frames "$T/v.avi" "$T/fr" 20 "$CAL"
"$CLI" detect --weights "$W" --list "$T/fr/list.txt" --out "$T/full" --quiet --threads 1 >/dev/null
[ "$(count "$T/full")" = 20 ]
"$CLI" detect --weights "$W" --list "$T/fr/list.txt" --out "$T/part" --quiet --threads 1 >/dev/null &
pid=$!
for _ in $(seq 3000); do [ "$(count "$T/part")" -ge 3 ] && break; sleep 0.01; done
kill -KILL $pid; wait $pid 2>/dev/null || true; pid=
done_before=$(count "$T/part")
[ "$done_before" -lt 20 ] || { echo "the run finished before the kill; nothing was tested"; exit 1; }
# whatever is visible is complete: every JSON parses, every label file has whole 16-field lines
$PY - "$T/part" <<'PY'
import glob, json, sys
for f in glob.glob(sys.argv[1] + "/f*.json"):
    json.load(open(f))
for f in glob.glob(sys.argv[1] + "/f*.txt"):
    data = open(f).read()
    assert data == "" or data.endswith("\n"), f
    assert all(len(l.split()) == 16 for l in data.splitlines()), f
PY
"$CLI" detect --weights "$W" --list "$T/fr/list.txt" --out "$T/part" --quiet --threads 1 --resume > "$T/resume.log"
skipped=$(sed -n 's/^\([0-9]*\) frame(s) skipped as complete.*/\1/p' "$T/resume.log")
[ "$skipped" -ge 3 ] && [ "$skipped" -ge $((done_before - 1)) ] && [ "$skipped" -lt 20 ] \
    || { echo "resume skipped $skipped frames, $done_before were complete"; cat "$T/resume.log"; exit 1; }
for f in "$T"/full/*; do cmp "$f" "$T/part/$(basename "$f")"; done
[ "$(ls "$T/part" | wc -l)" = 40 ]
echo "resume: $skipped of 20 frames skipped, outputs identical to the uninterrupted run"

# 2. the weights file changes under a running process
PYTHONPATH="$SRC/reference" $PY - "$W" "$T/other.safetensors" <<'PY'
import sys
from p3d_ref import st
t, m = st.load(sys.argv[1])
st.save(sys.argv[2], {k: (v * 0.9 if k.endswith(".weight") and v.ndim == 4 else v) for k, v in t.items()}, m)  # conv weights
PY
cp "$W" "$T/model.safetensors"
M="$T/model.safetensors"
N=150
$PY "$H" video "$T/000042.png" "$T/long.avi" $N
"$CLI" detect --weights "$W" --video "$T/long.avi" --calib "$CAL" --jsonl "$T/ref.jsonl" 2>/dev/null
"$CLI" detect --weights "$T/other.safetensors" --video "$T/long.avi" --calib "$CAL" --max-frames 5 \
    --jsonl "$T/other.jsonl" 2>/dev/null
"$CLI" detect --weights "$M" --video "$T/long.avi" --calib "$CAL" --jsonl "$T/run.jsonl" 2> "$T/run.err" &
pid=$!
for _ in $(seq 3000); do [ -f "$T/run.jsonl" ] && [ "$(wc -l < "$T/run.jsonl")" -ge 2 ] && break; sleep 0.01; done
cp "$T/other.safetensors" "$M"                    # in place: truncate + write
sleep 0.05; truncate -s 100 "$M"; sleep 0.05      # in place: truncation
cp "$T/other.safetensors" "$T/.model.new" && mv "$T/.model.new" "$M"   # the safe way: rename over
k=$(wc -l < "$T/run.jsonl")
[ "$k" -lt $N ] || { echo "the run ended before its weights file changed; nothing was tested"; exit 1; }
st=0; wait $pid || st=$?; pid=
[ $st = 0 ] || { echo "the run exited $st while its weights file changed"; cat "$T/run.err"; exit 1; }
cmp "$M" "$T/other.safetensors"
$PY - "$T/ref.jsonl" "$T/run.jsonl" "$T/other.jsonl" $N <<'PY'
import json, sys
strip = lambda l: {k: v for k, v in json.loads(l).items() if k not in ("wall_ms", "source")}
ref, run, other = ([strip(l) for l in open(f)] for f in sys.argv[1:4])
n = int(sys.argv[4])
assert len(ref) == n and len(run) == n, (len(ref), len(run))
assert all("error" not in j for j in run), [j for j in run if "error" in j][:1]
assert run == ref, "a frame's output differs from the old weights' output"
assert other != ref[:len(other)], "the replacement weights give the same outputs: the test proves nothing"
print(f"weights update: {n} frames, all equal to the old weights' outputs")
PY
echo "detect_durable: OK"
