#!/bin/bash
# Engine vs PyTorch (default allocator and jemalloc) vs ONNX Runtime on the same ResNet weights.
#   bash bench/compare/run.sh
# Env: DEPTHS (18,50,101) SIZES (224x224,432x768,864x1536) THREADS (1,2) REPS (5 timed runs after
# 2 warm-ups, per runner process) ROUNDS (3: each peer runs once per round, alternating; a peer's
# time is the median of its round medians) P3D_BUILD_DIR (build-compare) P3D_COMPARE_DIR (/tmp/p3d_compare:
# exported weights/ONNX, node_modules). Installs what it needs: libjemalloc2 (apt), python3-torch
# and python3-torchvision (apt, if missing), onnxruntime-node (npm, ONNXRUNTIME_NODE_INSTALL=skip:
# its linux-x64 CPU library ships inside the package).
# The environment is passed to every peer: on a machine shared with other jobs, set
# OMP_WAIT_POLICY=PASSIVE (engine and PyTorch both use OpenMP; ORT has its own pool), because
# OpenMP's default spin-waiting collapses multi-threaded runs when the cores are oversubscribed.
set -euo pipefail
SRC=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=${P3D_BUILD_DIR:-$SRC/build-compare}
WORK=${P3D_COMPARE_DIR:-/tmp/p3d_compare}
export DEPTHS=${DEPTHS:-18,50,101} SIZES=${SIZES:-224x224,432x768,864x1536} THREADS=${THREADS:-1,2} REPS=${REPS:-5} ROUNDS=${ROUNDS:-3}
mkdir -p "$WORK"

bash "$SRC/bench/compare/setup_peers.sh" "$WORK"

echo "building bench_resnet in $BUILD" >&2
cmake -S "$SRC" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD" -j2 --target bench_resnet bench_layers >&2

echo "exporting weights to $WORK" >&2
export PYTHONPATH="$SRC/reference"  # the reference package p3d_ref (export.py, run_torch.py)
/usr/bin/python3 "$SRC/bench/compare/export.py" "$WORK" "$DEPTHS" "$SIZES" >&2

exec /usr/bin/python3 "$SRC/bench/compare/compare.py" --engine "$BUILD/bench/bench_resnet" --work "$WORK" \
    --depths "$DEPTHS" --sizes "$SIZES" --threads "$THREADS" --reps "$REPS" --rounds "$ROUNDS"
