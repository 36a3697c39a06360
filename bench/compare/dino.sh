#!/bin/bash
# DINO (reference p3d_ref/dino.py, random weights) in the engine vs ONNX Runtime vs PyTorch, same
# weights and input:  bash bench/compare/dino.sh
# Env: SIZES (864x1536) THREADS (2) REPS (2 timed frames after WARMUP (1) warm-ups, per process;
# TORCH_REPS / TORCH_WARMUP override them for PyTorch, whose grid_sample encoder is minutes per
# frame here) ROUNDS (3: each peer runs once per round, alternating; a peer's time is the median of
# its round medians, its RSS the largest) CONFIG (DINO config JSON over dino.DEFAULT_CONFIG, {} =
# R50 4-scale) SEED (0) P3D_BUILD_DIR (build-compare) P3D_COMPARE_DIR (/tmp/p3d_compare: exported
# weights / ONNX / inputs / outputs, node_modules). Installs what it needs as run.sh does:
# python3-torch (apt, if missing), onnxruntime-node (npm, ONNXRUNTIME_NODE_INSTALL=skip).
# Exports once per size (dino_export.py: engine weights file, ONNX opset 16 of the unmodified
# reference forward, raw input), then dino_compare.py runs the peers; last line = JSON summary.
# The environment is passed to every peer: on a shared machine set OMP_WAIT_POLICY=PASSIVE (see run.sh).
set -euo pipefail
SRC=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=${P3D_BUILD_DIR:-$SRC/build-compare}
WORK=${P3D_COMPARE_DIR:-/tmp/p3d_compare}
SIZES=${SIZES:-864x1536} THREADS=${THREADS:-2} REPS=${REPS:-2} WARMUP=${WARMUP:-1} ROUNDS=${ROUNDS:-3}
TORCH_REPS=${TORCH_REPS:-$REPS} TORCH_WARMUP=${TORCH_WARMUP:-$WARMUP} CONFIG=${CONFIG:-'{}'} SEED=${SEED:-0}
mkdir -p "$WORK"

bash "$SRC/bench/compare/setup_peers.sh" "$WORK"

echo "building bench_dino, bench_layers in $BUILD" >&2
cmake -S "$SRC" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD" -j2 --target bench_dino bench_layers >&2

echo "exporting DINO to $WORK" >&2
export PYTHONPATH="$SRC/reference"  # the reference package p3d_ref
/usr/bin/python3 "$SRC/bench/compare/dino_export.py" "$WORK" "$SIZES" "$CONFIG" "$SEED" >&2
TAG=$(cd "$SRC/bench/compare" && /usr/bin/python3 -c "import sys; from dino_export import tag_of; print(tag_of(*sys.argv[1:]))" "$CONFIG" "$SEED")

exec /usr/bin/python3 "$SRC/bench/compare/dino_compare.py" --engine "$BUILD/bench/bench_dino" --work "$WORK" \
    --tag "$TAG" --sizes "$SIZES" --threads "$THREADS" --reps "$REPS" --warmup "$WARMUP" \
    --torch-reps "$TORCH_REPS" --torch-warmup "$TORCH_WARMUP" --rounds "$ROUNDS"
