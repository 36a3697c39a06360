#!/usr/bin/env bash
# pro3d detect --baseline proj-prior (no weights) against the float64 reference
# reference/p3d_ref/proj_prior.py on the DAIR calibration of tests/data/calib: the KITTI lines
# must agree within 1e-3 m / rad (2D box 1e-2 px), for the default fixed yaw and for
# "facing_camera" through --baseline-config; a prompt above the horizon is unlifted; bad
# invocations fail with exit 2.
set -euo pipefail
CLI=${P3D_CLI:?}
SRC=${P3D_SOURCE_DIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
CAL="$SRC/tests/data/calib/dair_intrinsic.json,$SRC/tests/data/calib/dair_l2c.json"
/usr/bin/python3 - "$T" <<'PY'
import json, sys
import numpy as np, cv2
out = sys.argv[1]
cv2.imwrite(f"{out}/000007.png", np.full((1080, 1920, 3), 90, np.uint8))
dets = [
    {"box": [800.5, 400.25, 1100.75, 700.5], "class_name": "car", "score": 0.9},
    {"box": [100, 500, 420, 830], "class_name": "truck", "score": 0.8},
    {"box": [1500, 300, 1800, 560], "class_name": "bus", "score": 0.7},
    {"box": [960, 600, 1000, 760], "class_name": "pedestrian", "score": 0.6},
    {"box": [1200, 650, 1280, 900], "class_id": 5, "score": 0.55},   # cyclist
    {"box": [300, 800, 500, 1079], "class_name": "van"},            # score 1
    {"box": [1700, 700, 1950, 900], "class_name": "motorcyclist", "score": 0.5},  # clipped at x 1920
    {"box": [900, 20, 1000, 80], "class_name": "car", "score": 0.95},  # above the horizon
]
json.dump({"detections": dets}, open(f"{out}/prompts.json", "w"))
json.dump({"yaw_prior": "facing_camera"}, open(f"{out}/facing.json", "w"))
PY
export PYTHONPATH="$SRC/reference${PYTHONPATH:+:$PYTHONPATH}"
compare() {  # got.txt expected.txt
    /usr/bin/python3 - "$1" "$2" <<'PY'
import sys
got = [l.split() for l in open(sys.argv[1]) if l.strip()]
exp = [l.split() for l in open(sys.argv[2]) if l.strip()]
assert len(exp) == 7, f"reference: {len(exp)} lines, expected 7 (one prompt is above the horizon)"
assert len(got) == len(exp), f"{len(got)} lines, expected {len(exp)}"
types = [e[0] for e in exp]
assert types == ["Car", "Car", "Car", "Pedestrian", "Cyclist", "Car", "Cyclist"], types
for i, (g, e) in enumerate(zip(got, exp)):
    assert len(g) == 16 and g[:3] == e[:3], f"line {i}: {g[:3]} vs {e[:3]}"
    for c in range(3, 16):
        a, b = float(g[c]), float(e[c])
        tol = 1e-2 if 4 <= c <= 7 else 1e-3  # 2D box in pixels; the rest in m / rad / score
        assert abs(a - b) <= tol, f"line {i} col {c}: {a} vs {b}"
print(f"{len(got)} lines match the reference")
PY
}
"$CLI" detect --baseline proj-prior --image "$T/000007.png" --calib "$CAL" --prompts "$T/prompts.json" \
    --out "$T/out" >/dev/null
/usr/bin/python3 -m p3d_ref.proj_prior "$SRC/tests/data/calib/dair_intrinsic.json" \
    "$SRC/tests/data/calib/dair_l2c.json" "$T/prompts.json" 1920 1080 >"$T/exp.txt"
compare "$T/out/000007.txt" "$T/exp.txt"
/usr/bin/python3 - "$T/out/000007.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
assert j["unlifted"] == [7], j["unlifted"]
assert [o["prompt"] for o in j["objects"]] == [0, 1, 2, 3, 4, 5, 6], [o["prompt"] for o in j["objects"]]
assert len(j["prompts"]) == 8
print("json: prompt links and unlifted as expected")
PY
"$CLI" detect --baseline proj-prior --baseline-config "$T/facing.json" --image "$T/000007.png" --calib "$CAL" \
    --prompts "$T/prompts.json" --out "$T/facing" >/dev/null
/usr/bin/python3 -m p3d_ref.proj_prior "$SRC/tests/data/calib/dair_intrinsic.json" \
    "$SRC/tests/data/calib/dair_l2c.json" "$T/prompts.json" 1920 1080 --yaw-prior facing_camera >"$T/exp_f.txt"
compare "$T/facing/000007.txt" "$T/exp_f.txt"
if cmp -s "$T/facing/000007.txt" "$T/out/000007.txt"; then echo "facing_camera changed nothing"; exit 1; fi
# errors: exit 2 with one line
expect_fail() {
    local msg=$1; shift
    set +e
    "$@" >"$T/err.out" 2>"$T/err.txt"
    local rc=$?
    set -e
    if [ $rc -ne 2 ] || ! grep -q -- "$msg" "$T/err.txt"; then
        echo "expected exit 2 with '$msg', got $rc:"; cat "$T/err.txt"; exit 1
    fi
}
expect_fail "either --weights or --baseline" "$CLI" detect --image "$T/000007.png" --calib "$CAL" --out "$T/e"
expect_fail "the baselines are" "$CLI" detect --baseline nope --image "$T/000007.png" --calib "$CAL" \
    --prompts "$T/prompts.json" --out "$T/e"
expect_fail "needs 2D prompts" "$CLI" detect --baseline proj-prior --image "$T/000007.png" --calib "$CAL" --out "$T/e"
echo '{"yaw_prior": "sideways"}' >"$T/bad.json"
expect_fail "yaw_prior" "$CLI" detect --baseline proj-prior --baseline-config "$T/bad.json" --image "$T/000007.png" \
    --calib "$CAL" --prompts "$T/prompts.json" --out "$T/e"
echo "proj_prior: ok"
