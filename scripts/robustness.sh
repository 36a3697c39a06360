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
