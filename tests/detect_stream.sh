#!/usr/bin/env bash
# pro3d detect --video / --watch on the tiny BEVHeight of tests/bevgeom/make_detect_case.py
# (docs/reliability.md "Stream input"):
# 1. --video on an MJPG file: one JSON line per frame, each equal to single-frame `detect` on the
#    same decoded frame;
# 2. --watch: files dropped while the run goes on (two good, a corrupt one, a wrong-size one, an
#    old one that is late for --max-latency-ms) give one line each, in name order, the bad ones
#    with "error"/"kind" and a line on stderr; SIGTERM ends the idle run with status 0;
# 3. SIGTERM in the middle of a long video: status 0, every line complete and equal to the
#    single-frame output of its frame, consecutive from frame 0.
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

wait_lines() {  # FILE N: wait (up to 120 s) until FILE has N lines
    for _ in $(seq 1200); do
        [ -f "$1" ] && [ "$(wc -l < "$1")" -ge "$2" ] && return 0
        sleep 0.1
    done
    echo "timed out waiting for $2 lines in $1"; cat "$1" 2>/dev/null || true; exit 1
}

# 1. a video file
$PY "$H" video "$T/000042.png" "$T/v.avi" 8
$PY "$H" frames "$T/v.avi" "$T/fr" 8 "$CAL"
"$CLI" detect --weights "$W" --list "$T/fr/list.txt" --out "$T/single" --quiet --threads 2 >/dev/null
"$CLI" detect --weights "$W" --video "$T/v.avi" --calib "$CAL" --threads 2 > "$T/v.jsonl" 2> "$T/v.err"
$PY "$H" compare "$T/v.jsonl" "$T/single" 8
grep -q "8 frame(s) taken, 8 detected" "$T/v.err"
# --jsonl appends: a second run adds 8 more lines
"$CLI" detect --weights "$W" --video "$T/v.avi" --calib "$CAL" --jsonl "$T/v2.jsonl" --max-frames 3 2>/dev/null
[ "$(wc -l < "$T/v2.jsonl")" = 3 ]

# 2. a watched folder: two files before the start, three dropped one by one while it runs
mkdir "$T/in"
drop() {  # SRC NAME [touch args]: write under a hidden name, then rename in (the writer protocol)
    cp "$1" "$T/in/.$2.part"
    [ $# -gt 2 ] && touch -d "$3" "$T/in/.$2.part"
    mv "$T/in/.$2.part" "$T/in/$2"
}
head -c 3000 /dev/urandom > "$T/corrupt.png"
$PY -c "import cv2,sys; cv2.imwrite(sys.argv[2], cv2.resize(cv2.imread(sys.argv[1]), (100, 50)))" \
    "$T/fr/f0000.png" "$T/small.png"
drop "$T/small.png" b_small.png      # present at the start: taken in name order
drop "$T/fr/f0000.png" a_good.png
"$CLI" detect --weights "$W" --watch "$T/in" --calib "$CAL" --jsonl "$T/w.jsonl" --poll-ms 50 \
    --max-latency-ms 600000 2> "$T/w.err" &
pid=$!
wait_lines "$T/w.jsonl" 2
drop "$T/corrupt.png" c_corrupt.png  # dropped while the run goes on
wait_lines "$T/w.jsonl" 3
drop "$T/fr/f0001.png" d_old.png "2 hours ago"
echo "not an image" > "$T/in/notes.txt"
wait_lines "$T/w.jsonl" 4
drop "$T/fr/f0001.png" e_good.png
wait_lines "$T/w.jsonl" 5
sleep 0.3  # a few idle scans: nothing is taken twice
kill -TERM $pid
st=0; wait $pid || st=$?; pid=
[ $st = 0 ] || { echo "watch run exited $st after SIGTERM"; cat "$T/w.err"; exit 1; }
PYTHONPATH="$SRC/tests/stream" $PY - "$T/w.jsonl" "$T/single" "$T/in" <<'PY'
import json, os, sys
from stream_case import strip
lines = [json.loads(l) for l in open(sys.argv[1])]
names = [os.path.basename(j["source"]) for j in lines]
assert names == ["a_good.png", "b_small.png", "c_corrupt.png", "d_old.png", "e_good.png"], names
assert [j["frame"] for j in lines] == list(range(5))
assert [j.get("kind") for j in lines] == [None, "size", "decode", "late", None], [j.get("kind") for j in lines]
assert all("error" in lines[i] for i in (1, 2, 3)), lines
for i, f in ((0, "f0000"), (4, "f0001")):
    assert strip(lines[i]) == strip(json.load(open(os.path.join(sys.argv[2], f + ".json")))), f"line {i}"
print("watch: 5 lines in name order, 3 skipped with their reasons")
PY
[ "$(grep -c "): skipped (" "$T/w.err")" = 3 ]
grep -q "stopped by SIGTERM" "$T/w.err"

# 3. SIGTERM in the middle of a long video
N=400
$PY "$H" video "$T/000042.png" "$T/long.avi" $N
"$CLI" detect --weights "$W" --video "$T/long.avi" --calib "$CAL" --threads 2 > "$T/long.jsonl" 2> "$T/long.err" &
pid=$!
wait_lines "$T/long.jsonl" 5
kill -TERM $pid
st=0; wait $pid || st=$?; pid=
[ $st = 0 ] || { echo "video run exited $st after SIGTERM"; cat "$T/long.err"; exit 1; }
grep -q "stopped by SIGTERM" "$T/long.err"
k=$($PY "$H" check_lines "$T/long.jsonl")
[ "$k" -lt $N ] || { echo "the run ended before SIGTERM arrived ($k lines)"; exit 1; }
$PY "$H" frames "$T/long.avi" "$T/fr2" "$k" "$CAL"
"$CLI" detect --weights "$W" --list "$T/fr2/list.txt" --out "$T/single2" --quiet --threads 2 >/dev/null
$PY "$H" compare "$T/long.jsonl" "$T/single2" "$k"

# bad stream flags: one line, status 2
for args in "--video $T/nope.avi --calib $CAL" "--watch $T/nope --calib $CAL" "--video $T/v.avi" \
            "--video $T/v.avi --watch $T/in --calib $CAL" "--video $T/v.avi --calib $CAL --out $T/o"; do
    st=0; "$CLI" detect --weights "$W" $args > /dev/null 2> "$T/bad.err" || st=$?
    [ $st = 2 ] || { echo "detect $args: status $st, expected 2"; cat "$T/bad.err"; exit 1; }
done
echo "detect_stream: OK"
