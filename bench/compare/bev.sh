#!/bin/bash
# The BEVHeight (R101, 864x1536, 256x256 BEV) and Pro3D (pro3d_r101, 6-channel stem, K prompts,
# joint) 3D branches in the engine vs ONNX Runtime vs PyTorch, part by part (bev_parts.py: image
# backbone + neck, Pro3D's prompt encoder + two-way fusion, HeightNet with its DCN as ONNX
# DeformConv-19, lift + voxel pooling as ONNX ScatterElements-add, BEV trunk/neck/encoder + heads), same
# random weights and frame:  bash bench/compare/bev.sh
# Env: KINDS (bevheight,pro3d) THREADS (2) REPS (2 timed runs after WARMUP (1) warm-ups, per
# process; TORCH_REPS / TORCH_WARMUP override them for PyTorch, ~20 s a frame here) ROUNDS (2: each
# peer runs once per round, alternating; a part's time is the median of its round medians) K (10
# Pro3D prompts) P3D_BUILD_DIR (build-compare) P3D_COMPARE_DIR (/tmp/p3d_compare: weights, frames,
# ONNX parts and outputs under bev/ and pro3d/, node_modules). Installs what it needs as run.sh
# does (setup_peers.sh) plus python3-onnx (apt: the opset-19 graph edit of bev_export.py).
# Exports once per model (bev_export.py), then bev_compare.py runs the peers; last line = JSON.
# The environment is passed to every peer: on a shared machine set OMP_WAIT_POLICY=PASSIVE (see run.sh).
set -euo pipefail
SRC=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=${P3D_BUILD_DIR:-$SRC/build-compare}
WORK=${P3D_COMPARE_DIR:-/tmp/p3d_compare}
KINDS=${KINDS:-bevheight,pro3d} THREADS=${THREADS:-2} REPS=${REPS:-2} WARMUP=${WARMUP:-1} ROUNDS=${ROUNDS:-2}
TORCH_REPS=${TORCH_REPS:-$REPS} TORCH_WARMUP=${TORCH_WARMUP:-$WARMUP} K=${K:-10}
mkdir -p "$WORK"

bash "$SRC/bench/compare/setup_peers.sh" "$WORK"
if ! /usr/bin/python3 -c "import onnx" 2>/dev/null; then
    echo "installing python3-onnx" >&2
    apt-get update -qq && apt-get install -y -qq python3-onnx >&2
fi

echo "building bench_bev, bench_pro3d, bench_layers in $BUILD" >&2
cmake -S "$SRC" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD" -j2 --target bench_bev bench_pro3d bench_layers >&2

export PYTHONPATH="$SRC/reference"  # the reference package p3d_ref
for kind in ${KINDS//,/ }; do
    case $kind in
        bevheight) dir=$WORK/bev ;;
        pro3d) dir=$WORK/pro3d ;;
        *) echo "bev.sh: KINDS: unknown model '$kind' (bevheight, pro3d)" >&2; exit 2 ;;
    esac
    echo "exporting $kind to $dir" >&2
    mkdir -p "$dir"
    OMP_NUM_THREADS=$THREADS /usr/bin/python3 "$SRC/bench/compare/bev_export.py" "$kind" "$dir" "$K" >&2
done

exec /usr/bin/python3 "$SRC/bench/compare/bev_compare.py" --build "$BUILD" --work "$WORK" --kinds "$KINDS" \
    --threads "$THREADS" --reps "$REPS" --warmup "$WARMUP" --torch-reps "$TORCH_REPS" \
    --torch-warmup "$TORCH_WARMUP" --rounds "$ROUNDS" --k "$K"
