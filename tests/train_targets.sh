#!/usr/bin/env bash
# Training targets and DN construction against hand-computed values (tests/train/targets_check.py).
set -euo pipefail
SRC=${P3D_SOURCE_DIR:-.}
PYTHONPATH="$SRC/reference" nice -n 10 /usr/bin/python3 "$SRC/tests/train/targets_check.py"
