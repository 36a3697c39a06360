#!/usr/bin/env bash
# Trains the ablation rows that are not bundled (docs/models.md "Ablation") with the bundled models'
# recipe (scripts/train_models.sh: same data, seed, optimiser, 3 epochs, one CPU thread each) and
# exports them next to each other:
#   bev_tiny_fg        BEVHeight-tiny, functionality grouping (vehicle / cyclist / pedestrian heads)
#   bev_tiny_prior     BEVHeight-tiny + scene prior (appearance grouping, 6-channel input)
#   pro3d_tiny_pp      Pro3D-tiny, per-prompt fusion (scene prior, functionality grouping); one
#                      sample per prompt makes an epoch 13054 steps, so this row stops at the
#                      joint rows' 3216 optimiser steps (batch 2; the lr stays 4e-4: no epoch ends)
#   pro3d_tiny_noprior Pro3D-tiny, joint fusion, no scene prior
# usage: scripts/train_ablation.sh [WORK_DIR] [OUT_DIR] [ROW...]
#   WORK_DIR (data/train_models): the data of scripts/train_models.sh (rendered here if missing);
#   OUT_DIR (data/ablation_models); ROWs: a subset of the four names (default all, two at a time:
#   P3D_TRAIN_JOBS, default 2).
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-data/train_models}
OUT=${2:-data/ablation_models}
shift $(( $# > 2 ? 2 : $# ))
ROWS=("$@")
[ ${#ROWS[@]} -gt 0 ] || ROWS=(bev_tiny_fg bev_tiny_prior pro3d_tiny_pp pro3d_tiny_noprior)
P=build/pro3d
PY=(env PYTHONPATH=reference /usr/bin/python3)
[ -x "$P" ] || { echo "train_ablation: $P missing (bash scripts/build.sh)" >&2; exit 2; }
D=$WORK/syn
if [ ! -f "$D/prior/cam07_night.png" ]; then
    # the data and priors of the bundled models (train_models.sh renders them before training)
    P3D_TRAIN_ONLY_DATA=1 bash scripts/train_models.sh "$WORK" "$OUT"
fi
mkdir -p "$OUT"
R=$WORK/runs
PRI=(--prior "$D/prior/cam{camera:02d}_{tod}.png")
COMMON=(--heatmap-bias-init -2.19 --lr 4e-4 --epochs 3 --milestones 2 --batch 2 --save-every 500 --eval-cli "$P" -q)
FG='{"tasks": [["car", "truck", "construction_vehicle", "bus", "trailer", "barrier"], ["motorcycle", "bicycle"], ["pedestrian", "traffic_cone"]], "min_radius": [4, 0.85, 0.175]}'
train_row() {
    local r=$1 args
    case $r in
        bev_tiny_fg) args=(--config bev_tiny --set "$FG") ;;
        bev_tiny_prior) args=(--config bev_tiny "${PRI[@]}") ;;
        pro3d_tiny_pp) args=(--config pro3d_tiny --fusion per_prompt "${PRI[@]}" --max-steps 3216) ;;
        pro3d_tiny_noprior) args=(--config pro3d_tiny --no-prior) ;;
        *) echo "train_ablation: unknown row '$r' (bev_tiny_fg bev_tiny_prior pro3d_tiny_pp pro3d_tiny_noprior)" >&2; return 2 ;;
    esac
    local resume=()
    [ -f "$R/$r/last.pt" ] && resume=(--resume "$R/$r/last.pt")
    if [ ! -f "$R/$r/done" ]; then  # an interrupted run resumes from its last checkpoint
        "${PY[@]}" reference/train.py --data "$D" --out "$R/$r" "${args[@]}" "${COMMON[@]}" "${resume[@]}"
        touch "$R/$r/done"
    fi
    local flag=--pro3d ck=$R/$r/best.pt
    [[ $r == bev_* ]] && flag=--ckpt
    [ -f "$ck" ] || ck=$R/$r/last.pt  # a run stopped by --max-steps before an epoch's validation
    "${PY[@]}" reference/export.py $flag "$ck" --config "$(cat "$R/$r/model_config.json")" \
        --preprocess '{"src_dim": [1080, 1920]}' --label-export '{"score_threshold": 0.3}' --dtype F16 \
        --out "$OUT/$r.safetensors"
}
JOBS=${P3D_TRAIN_JOBS:-2}
pids=()
for r in "${ROWS[@]}"; do
    train_row "$r" &
    pids+=($!)
    if [ ${#pids[@]} -ge "$JOBS" ]; then wait "${pids[0]}"; pids=("${pids[@]:1}"); fi
done
for p in "${pids[@]}"; do wait "$p"; done
ls -l "$OUT"
