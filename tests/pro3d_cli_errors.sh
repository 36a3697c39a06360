#!/usr/bin/env bash
# pro3d detect on a Pro3D model with bad prompts / prior input: exit status 2 and exactly one line
# on stderr naming the file (and the prompt index) of the problem (docs/pro3d.md
# "The frame pipeline": prompt rules, kMaxPrompts = 512, the scene-prior rules).
set -uo pipefail
CLI=${P3D_CLI:?}
SRC=${P3D_SOURCE_DIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fail=0
# expect STATUS PATTERN -- command...
expect() {
    local want=$1 pat=$2
    shift 3
    "$@" >"$T/out.txt" 2>"$T/err.txt"
    local rc=$?
    local lines
    lines=$(wc -l <"$T/err.txt")
    if [ "$rc" != "$want" ] || [ "$lines" != 1 ] || ! grep -q -- "$pat" "$T/err.txt"; then
        echo "FAIL (rc $rc, $lines stderr lines, want $want /$pat/): $*"
        cat "$T/err.txt"
        fail=1
    fi
}
PYTHONPATH="$SRC/reference" /usr/bin/python3 "$SRC/tests/bevgeom/make_pro3d_case.py" "$T/case" >/dev/null || exit 1
PYTHONPATH="$SRC/reference" /usr/bin/python3 "$SRC/tests/bevgeom/make_detect_case.py" "$T/bev" >/dev/null || exit 1
C="$T/case"
W="$C/tiny_joint.safetensors"
RUN=(--weights "$W" --image "$C/000007.png" --calib "$C/intr.json,$C/l2c.json" --prior "$C/prior.png" --out "$T/o")
# the case's image is 160x84: prompts in its pixels
p() { printf '%s' "$2" >"$T/$1.json"; }
p ok '{"detections": [{"box": [10, 10, 50, 40], "class_name": "car", "score": 0.9}]}'
p nobox '{"detections": [{"box": [10, 10, 50, 40], "class_name": "car"}, {"class_name": "car", "score": 0.5}]}'
p nocls '[{"box": [10, 10, 50, 40], "score": 0.5}]'
p nan '[{"box": [10, NaN, 50, 40], "class_name": "car"}]'
p null '[{"box": [10, 10, null, 40], "class_name": "car"}]'
p outside '[{"box": [10, 10, 50, 40], "class_name": "car"}, {"box": [170, 10, 200, 40], "class_name": "van"}]'
p above '[{"box": [10, -40, 50, -1], "class_name": "car"}]'
p zero '[{"box": [10, 10, 10, 40], "class_name": "car"}]'
p negative '[{"box": [10, 40, 50, 20], "class_name": "car"}]'
p unknown '[{"box": [10, 10, 50, 40], "class_name": "lorry"}]'
p clsid '[{"box": [10, 10, 50, 40], "class_id": 9}]'
p clsneg '[{"box": [10, 10, 50, 40], "class_id": -1}]'
p score '[{"box": [10, 10, 50, 40], "class_id": 0, "score": 1.5}]'
p notjson 'car 10 10 50 40'
p overflow '[{"box": [10, 10, 50, 1e600], "class_id": 0}]'
p deep "$(printf '[%.0s' $(seq 100))$(printf ']%.0s' $(seq 100))"
/usr/bin/python3 -c "import json; json.dump([{'box': [1, 1, 9, 9], 'class_id': 0}] * 513, open('$T/many.json', 'w'))"
/usr/bin/python3 -c "import json; json.dump([{'box': [1, 1, 9, 9], 'class_id': 0}] * 512, open('$T/max.json', 'w'))"
/usr/bin/python3 -c "import cv2, numpy as np; cv2.imwrite('$T/prior_small.png', np.zeros((42, 80, 3), np.uint8))"

# the good prompts run (so the failures below are the prompts' / prior's), and 512 prompts are accepted
"${CLI}" detect "${RUN[@]}" --prompts "$T/ok.json" >/dev/null 2>"$T/err.txt" || { echo "FAIL: good prompts"; cat "$T/err.txt"; fail=1; }
"${CLI}" detect "${RUN[@]/$T\/o/$T/o512}" --prompts "$T/max.json" >/dev/null 2>"$T/err.txt" ||
    { echo "FAIL: 512 prompts"; cat "$T/err.txt"; fail=1; }
expect 2 "nobox.json: prompt 1: missing key 'box'" -- "$CLI" detect "${RUN[@]}" --prompts "$T/nobox.json"
expect 2 "nocls.json: prompt 0: missing key 'class_name' or 'class_id'" -- "$CLI" detect "${RUN[@]}" --prompts "$T/nocls.json"
expect 2 "nan.json: not valid JSON" -- "$CLI" detect "${RUN[@]}" --prompts "$T/nan.json"
expect 2 "null.json: prompt 0: box values must be numbers" -- "$CLI" detect "${RUN[@]}" --prompts "$T/null.json"
expect 2 "outside.json: prompt 1: .*outside the 160x84 image" -- "$CLI" detect "${RUN[@]}" --prompts "$T/outside.json"
expect 2 "above.json: prompt 0: .*outside the 160x84 image" -- "$CLI" detect "${RUN[@]}" --prompts "$T/above.json"
expect 2 "zero.json: prompt 0: .*zero or negative size" -- "$CLI" detect "${RUN[@]}" --prompts "$T/zero.json"
expect 2 "negative.json: prompt 0: .*zero or negative size" -- "$CLI" detect "${RUN[@]}" --prompts "$T/negative.json"
expect 2 "many.json: 513 prompts, more than the limit of 512" -- "$CLI" detect "${RUN[@]}" --prompts "$T/many.json"
expect 2 "unknown.json: prompt 0: unknown class 'lorry'" -- "$CLI" detect "${RUN[@]}" --prompts "$T/unknown.json"
expect 2 "clsid.json: prompt 0: class id 9 outside \[0, 9)" -- "$CLI" detect "${RUN[@]}" --prompts "$T/clsid.json"
expect 2 "clsneg.json: prompt 0: class id -1 outside" -- "$CLI" detect "${RUN[@]}" --prompts "$T/clsneg.json"
expect 2 "score.json: prompt 0: score" -- "$CLI" detect "${RUN[@]}" --prompts "$T/score.json"
expect 2 "overflow.json: not valid JSON" -- "$CLI" detect "${RUN[@]}" --prompts "$T/overflow.json"
expect 2 "deep.json: JSON nested deeper than 64 levels" -- "$CLI" detect "${RUN[@]}" --prompts "$T/deep.json"
expect 2 "notjson.json: not valid JSON" -- "$CLI" detect "${RUN[@]}" --prompts "$T/notjson.json"
head -c $((16 * 1024 * 1024 + 1)) /dev/zero | tr '\0' ' ' >"$T/huge.json"
expect 2 "huge.json: file is 16777217 bytes, more than the limit of 16777216 bytes" -- "$CLI" detect "${RUN[@]}" --prompts "$T/huge.json"
expect 2 "nosuch.json: cannot open the prompts file" -- "$CLI" detect "${RUN[@]}" --prompts "$T/nosuch.json"
# the scene prior
expect 2 "prior_small.png: scene prior is 80x42, the frame (.*000007.png) 160x84" -- "$CLI" detect --weights "$W" --image "$C/000007.png" \
    --calib "$C/intr.json,$C/l2c.json" --prior "$T/prior_small.png" --prompts "$T/ok.json" --out "$T/o"
expect 2 "000007.png: this model was trained with a scene prior" -- "$CLI" detect --weights "$W" --image "$C/000007.png" \
    --calib "$C/intr.json,$C/l2c.json" --prompts "$T/ok.json" --out "$T/o"
expect 2 "nosuch.png" -- "$CLI" detect "${RUN[@]/$C\/prior.png/$T/nosuch.png}" --prompts "$T/ok.json"
expect 2 "prior_small.png: the night prior is 80x42, the day prior 160x84" -- "$CLI" detect "${RUN[@]}" \
    --prior-night "$T/prior_small.png" --prompts "$T/ok.json"
expect 2 "prior-night needs --prior" -- "$CLI" detect --weights "$W" --image "$C/000007.png" \
    --calib "$C/intr.json,$C/l2c.json" --prior-night "$C/prior.png" --prompts "$T/ok.json" --out "$T/o"
expect 2 "night-luma" -- "$CLI" detect "${RUN[@]}" --prior-night "$C/prior.png" --night-luma 300 --prompts "$T/ok.json"
# no prompts and no 2D detector
expect 2 "needs 2D prompts" -- "$CLI" detect "${RUN[@]}"
# Pro3D inputs given to a BEVHeight model
B=(--weights "$T/bev/tiny.safetensors" --image "$T/bev/000042.png" --calib "$T/bev/intr.json,$T/bev/l2c.json" --out "$T/o")
expect 2 "tiny.safetensors: --prompts and --detector2d need Pro3D weights" -- "$CLI" detect "${B[@]}" --prompts "$T/ok.json"
# (a prior for a BEVHeight model: it takes one only with use_prior, tests/bev_cli_errors.sh)
expect 2 "000042.png: this model takes no scene prior" -- "$CLI" detect "${B[@]}" --prior "$T/bev/000042.png"
expect 2 "--winograd 'fast': expected per-call, stored or off" -- "$CLI" detect "${RUN[@]}" --winograd fast
expect 2 "--exact conflicts with --winograd stored" -- "$CLI" detect "${RUN[@]}" --exact --winograd stored
[ "$fail" = 0 ] && echo "pro3d_cli_errors: OK"
exit $fail
