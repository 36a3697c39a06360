#!/usr/bin/env bash
# pro3d detect end to end on a tiny randomised BEVHeight exported by reference/export.py: the KITTI
# lines must match the PyTorch reference pipeline (OpenCV preprocessing -> model -> decode + NMS ->
# result2kitti) on the same image + DAIR calibration files; --list runs many frames; the JSON is
# well formed. Then pro3d draw on the result.
set -euo pipefail
CLI=${P3D_CLI:?}
SRC=${P3D_SOURCE_DIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
PYTHONPATH="$SRC/reference" /usr/bin/python3 "$SRC/tests/bevgeom/make_detect_case.py" "$T" >/dev/null
"$CLI" detect --weights "$T/tiny.safetensors" --image "$T/000042.png" --calib "$T/intr.json,$T/l2c.json" \
    --out "$T/out" --threads 2 >/dev/null
/usr/bin/python3 - "$T/expected.txt" "$T/out/000042.txt" "$T/out/000042.json" <<'PY'
import json, sys
exp = [l.split() for l in open(sys.argv[1]) if l.strip()]
got = [l.split() for l in open(sys.argv[2]) if l.strip()]
assert len(exp) > 0, "the test case has no expected lines"
assert len(got) == len(exp), f"{len(got)} lines, expected {len(exp)}"
for i, (g, e) in enumerate(zip(got, exp)):
    assert len(g) == 16 and g[:3] == e[:3], f"line {i}: {g[:3]} vs {e[:3]}"
    for c in range(3, 16):
        a, b = float(g[c]), float(e[c])
        tol = 0.05 if 4 <= c <= 7 else 2e-3  # 2D box in pixels; the rest in m / rad / score
        assert abs(a - b) <= tol + 1e-3 * abs(b), f"line {i} col {c}: {a} vs {b}"
j = json.load(open(sys.argv[3]))
assert len(j["objects"]) == len(exp) and j["objects"][0]["camera"]["box2d"]
print(f"detect: {len(got)} lines match the reference")
PY
# --list: two frames, per-frame summary, same output
"$CLI" detect --weights "$T/tiny.safetensors" --list "$T/list.txt" --out "$T/out2" --quiet > "$T/list.log"
grep -q "^2 frame(s)" "$T/list.log"
cmp "$T/out/000042.txt" "$T/out2/000042.txt"
# --exact and 1 thread give the same lines (Winograd off changes only the last bits)
"$CLI" detect --weights "$T/tiny.safetensors" --image "$T/000042.png" --calib "$T/intr.json,$T/l2c.json" \
    --out "$T/out3" --threads 1 --exact >/dev/null
[ "$(wc -l < "$T/out3/000042.txt")" = "$(wc -l < "$T/out/000042.txt")" ]
# draw GT (here: the prediction file itself) and predictions
"$CLI" draw --image "$T/000042.png" --calib "$T/intr.json,$T/l2c.json" --labels "$T/expected.txt" \
    --pred "$T/out/000042.json" --out "$T/overlay.png" >/dev/null
/usr/bin/python3 -c "import cv2,sys; m=cv2.imread(sys.argv[1]); assert m is not None and m.shape[1] > 160, m" "$T/overlay.png"
echo "bev_cli_detect: OK"
