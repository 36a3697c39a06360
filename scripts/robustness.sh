#!/usr/bin/env bash
# Robustness to calibration error, as BEVHeight's study: the detectors get each frame's
# calibration with the camera turned by a sampled rotation (pitch about the camera x axis, roll
# about its optical axis, both N(0, sigma), seed fixed per frame), the image stays the true one;
# AP against the true GT. BEVHeight-tiny vs Pro3D-tiny (DINO-tiny prompts, scene prior) on the
# frames of a finished scripts/demo.sh run (docs/models.md "Robustness").
# usage: scripts/robustness.sh PRO3D_BINARY DEMO_DIR [SIGMAS_DEG...]   (default sigmas: 0 0.5 1 2)
set -euo pipefail
P=$(realpath "${1:?usage: robustness.sh PRO3D_BINARY DEMO_DIR [SIGMAS_DEG...]}")
DEMO=$(realpath "${2:?usage: robustness.sh PRO3D_BINARY DEMO_DIR [SIGMAS_DEG...]}")
shift 2
SIGMAS=("$@")
[ ${#SIGMAS[@]} -gt 0 ] || SIGMAS=(0 0.5 1 2)
SRC=$(cd "$(dirname "$0")/.." && pwd)
W=$SRC/pro3d/weights
R=$DEMO/robustness
CAMS=10
rm -rf "$R"
mkdir -p "$R"
echo "| sigma (deg) | model | Car 3D | Pedestrian 3D | Cyclist 3D | Car BEV | Pedestrian BEV | Cyclist BEV |"
echo "|---|---|---|---|---|---|---|---|"
for sg in "${SIGMAS[@]}"; do
    C=$R/calib_$sg
    /usr/bin/python3 - "$DEMO/data/calib/virtuallidar_to_camera" "$C" "$sg" <<'PY'
import glob, json, math, os, sys
import numpy as np
src, out, sigma = sys.argv[1], sys.argv[2], float(sys.argv[3])
os.makedirs(out, exist_ok=True)
for f in sorted(glob.glob(os.path.join(src, "*.json"))):
    s = os.path.basename(f)[:-5]
    js = json.load(open(f))
    R = np.array(js["rotation"], dtype=np.float64).reshape(3, 3)
    t = np.array(js["translation"], dtype=np.float64).reshape(3, 1)
    rng = np.random.default_rng([7, int(s)])
    p, r = np.radians(rng.normal(0.0, sigma, 2))
    Rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    Rz = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    D = Rz @ Rx  # the camera turned about its own centre: X_cam' = D X_cam
    js["rotation"] = (D @ R).tolist()
    js["translation"] = (D @ t).tolist()
    json.dump(js, open(os.path.join(out, s + ".json"), "w"))
PY
    for f in "$DEMO"/data/image/*.jpg; do
        s=$(basename "$f" .jpg)
        k=$(printf '%02d' $((10#$s % CAMS)))
        echo "$f $DEMO/data/calib/camera_intrinsic/$s.json,$C/$s.json" >>"$R/list_${sg}_cam$k.txt"
    done
    for l in "$R"/list_"${sg}"_cam*.txt; do
        k=${l##*_}
        k=${k%.txt}
        "$P" detect --weights "$W/bev_tiny.safetensors" --list "$l" --out "$R/bev_$sg" -q >/dev/null
        "$P" detect --weights "$W/pro3d_tiny.safetensors" --detector2d "$W/dino_tiny.safetensors" \
            --prior "$DEMO/prior/${k}_day.png" --prior-night "$DEMO/prior/${k}_night.png" --list "$l" \
            --out "$R/pro3d_$sg" -q >/dev/null 2>"$R/warnings_$sg.txt"
    done
    for m in bev pro3d; do
        "$P" eval --gt "$DEMO/data" --pred "$R/${m}_$sg" --json "$R/m_${m}_$sg.json" -q >/dev/null
        /usr/bin/python3 - "$R/m_${m}_$sg.json" "$sg" "$m" <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
name = {"bev": "BEVHeight-tiny", "pro3d": "Pro3D-tiny"}[sys.argv[3]]
v = [m[f"KITTI/{c}_{k}_moderate_loose"] for k in ("3D", "BEV") for c in ("Car", "Pedestrian", "Cyclist")]
print(f"| {sys.argv[2]} | {name} | " + " | ".join("%.2f" % x for x in v) + " |")
PY
    done
done
# the plot: vehicle AP vs sigma (docs/img/robustness_tiny.png is this file for sigmas 0 1 2)
/usr/bin/python3 - "$R" "${SIGMAS[@]}" <<'PY'
import json, sys
import cv2
import numpy as np
R, sig = sys.argv[1], sys.argv[2:]
W, H, m, smax, vmax = 640, 400, 60, max(float(s) for s in sig) or 1.0, 20.0
img = np.full((H, W, 3), 255, np.uint8)
def pt(s, v):
    return (int(m + float(s) / smax * (W - 2 * m)), int(H - m - min(v, vmax) / vmax * (H - 2 * m)))
txt = lambda s, p, sc=0.45: cv2.putText(img, s, p, cv2.FONT_HERSHEY_SIMPLEX, sc, (40, 40, 40), 1, cv2.LINE_AA)  # noqa: E731
for v in range(0, 21, 5):
    cv2.line(img, pt(0, v), pt(smax, v), (225, 225, 225), 1)
    txt(str(v), (m - 30, pt(0, v)[1] + 5))
for s in sig:
    txt(s, (pt(s, 0)[0] - 8, H - m + 20))
txt("calibration error sigma (deg, pitch and roll)", (m + 80, H - 15), 0.5)
txt("Vehicle AP R40 moderate (loose), held-out SynRoad frames", (m - 20, 25), 0.5)
series = [("bev", "3D", (200, 80, 0), "BEVHeight-tiny 3D"), ("bev", "BEV", (240, 170, 90), "BEVHeight-tiny BEV"),
          ("pro3d", "3D", (0, 0, 200), "Pro3D-tiny 3D"), ("pro3d", "BEV", (110, 110, 250), "Pro3D-tiny BEV")]
for i, (mdl, met, col, name) in enumerate(series):
    pts = [pt(s, json.load(open(f"{R}/m_{mdl}_{s}.json"))[f"KITTI/Car_{met}_moderate_loose"]) for s in sig]
    for a, b in zip(pts, pts[1:]):
        cv2.line(img, a, b, col, 2, cv2.LINE_AA)
    for p in pts:
        cv2.circle(img, p, 4, col, -1, cv2.LINE_AA)
    cv2.line(img, (W - 210, 60 + 20 * i), (W - 185, 60 + 20 * i), col, 2)
    txt(name, (W - 180, 65 + 20 * i))
cv2.imwrite(f"{R}/robustness.png", img)
print(f"plot: {R}/robustness.png")
PY
