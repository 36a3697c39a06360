#!/usr/bin/env bash
# Retrains the bundled models from scratch (docs/models.md) and exports them:
#   data: SynRoad, 8 cameras x 300 frames at 960x540 (seed 1, 10 % val), priors per camera and
#         time of day from its training frames (GT boxes masked, pro3d prior);
#   DINO-tiny (9 DAIR classes), Pro3D-tiny (joint fusion, scene prior, functionality grouping,
#   jittered GT prompts) and BEVHeight-tiny (appearance grouping), 3 epochs each, one CPU thread
#   each (DINO and the 3D models can run at once: P3D_TRAIN_PARALLEL=1, the default);
#   export: F16 storage, src_dim 1080x1920 (DAIR-V2X-I frames), label cut 0.3 (the paper's).
# usage: scripts/train_models.sh [WORK_DIR] [OUT_DIR]   (defaults: data/train_models, pro3d/weights;
#        P3D_TRAIN_ONLY_DATA=1: render the data and build the priors, train nothing)
# Needs the pro3d binary in build/ (scripts/build.sh) and Debian's python3-torch.
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-data/train_models}
OUT=${2:-pro3d/weights}
P=build/pro3d
PY=(env PYTHONPATH=reference /usr/bin/python3)
[ -x "$P" ] || { echo "train_models: $P missing (bash scripts/build.sh)" >&2; exit 2; }
mkdir -p "$WORK" "$OUT"
D=$WORK/syn
if [ ! -f "$D/data_info.json" ]; then
    "$P" synth --out "$D" --cameras 8 --frames 2400 --seed 1 --size 960x540 --val 0.1 -q
fi
# scene priors from the training frames of each camera and time of day (GT boxes masked)
if [ ! -f "$D/prior/cam07_night.png" ]; then
    "${PY[@]}" - "$D" <<'PY'
import json, os, sys
root = sys.argv[1]
info = json.load(open(os.path.join(root, "data_info.json")))
train = set(json.load(open(os.path.join(root, "single-infrastructure-split-data.json")))["train"])
for e in info:
    fid = os.path.basename(e["image_path"])[:-4]
    if fid in train:
        d = os.path.join(root, "prior_frames", f"cam{e['camera_id']:02d}_{'night' if e['night'] else 'day'}")
        os.makedirs(d, exist_ok=True)
        dst = os.path.join(d, fid + ".jpg")
        if not os.path.lexists(dst):
            os.symlink(os.path.abspath(os.path.join(root, e["image_path"])), dst)
PY
    mkdir -p "$D/prior"
    for d in "$D"/prior_frames/*; do
        "$P" prior --frames "$d" --boxes "$D/label/camera" --out "$D/prior/$(basename "$d").png" -q
    done
fi
[ "${P3D_TRAIN_ONLY_DATA:-0}" = 1 ] && exit 0  # scripts/train_ablation.sh: the data and priors only
R=$WORK/runs
dino() {
    "${PY[@]}" reference/train.py --data "$D" --config dino_tiny --out "$R/dino_tiny" \
        --set '{"resize_short": 256, "resize_max": 448, "num_queries": 100, "num_select": 100}' \
        --lr 2e-4 --lr-backbone 2e-4 --train-backbone --epochs 3 --milestones 2 --batch 2 --save-every 500 -q
}
threed() {
    "${PY[@]}" reference/train.py --data "$D" --config pro3d_tiny --out "$R/pro3d_tiny" \
        --prior "$D/prior/cam{camera:02d}_{tod}.png" --heatmap-bias-init -2.19 --lr 4e-4 \
        --epochs 3 --milestones 2 --batch 2 --save-every 500 --eval-cli "$P" -q
    "${PY[@]}" reference/train.py --data "$D" --config bev_tiny --out "$R/bev_tiny" \
        --heatmap-bias-init -2.19 --lr 4e-4 --epochs 3 --milestones 2 --batch 2 --save-every 500 --eval-cli "$P" -q
}
if [ "${P3D_TRAIN_PARALLEL:-1}" = 1 ]; then
    dino &
    pid=$!
    threed
    wait $pid
else
    dino
    threed
fi
EXP=(--preprocess '{"src_dim": [1080, 1920]}' --label-export '{"score_threshold": 0.3}' --dtype F16)
"${PY[@]}" reference/export.py --dino "$R/dino_tiny/dino.pth" --config "$(cat "$R/dino_tiny/model_config.json")" \
    --dtype F16 --out "$OUT/dino_tiny.safetensors"
"${PY[@]}" reference/export.py --pro3d "$R/pro3d_tiny/best.pt" --config "$(cat "$R/pro3d_tiny/model_config.json")" \
    "${EXP[@]}" --out "$OUT/pro3d_tiny.safetensors"
"${PY[@]}" reference/export.py --ckpt "$R/bev_tiny/best.pt" --config "$(cat "$R/bev_tiny/model_config.json")" \
    "${EXP[@]}" --out "$OUT/bev_tiny.safetensors"
ls -l "$OUT"
