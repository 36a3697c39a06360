#!/bin/bash
# Installs what the bench/compare peers need, if missing: libjemalloc2, python3-torch,
# python3-torchvision, python3-numpy (apt), node + npm (apt) and onnxruntime-node (npm into WORK,
# ONNXRUNTIME_NODE_INSTALL=skip: its linux-x64 CPU library ships inside the package).
# Usage: bench/compare/setup_peers.sh WORK   (run.sh and dino.sh call it)
set -euo pipefail
WORK=$1
mkdir -p "$WORK"
need_apt=()
[ -e /usr/lib/x86_64-linux-gnu/libjemalloc.so.2 ] || need_apt+=(libjemalloc2)
/usr/bin/python3 -c "import torch, torchvision, numpy" 2>/dev/null || need_apt+=(python3-torch python3-torchvision python3-numpy)
command -v node >/dev/null || need_apt+=(nodejs npm)
if [ ${#need_apt[@]} -gt 0 ]; then
    echo "installing ${need_apt[*]}" >&2
    apt-get update -qq && apt-get install -y -qq "${need_apt[@]}" >&2
fi
if [ ! -d "$WORK/node_modules/onnxruntime-node" ]; then
    echo "installing onnxruntime-node" >&2
    (cd "$WORK" && { [ -f package.json ] || echo '{"name":"p3d-compare","private":true}' >package.json; } &&
        ONNXRUNTIME_NODE_INSTALL=skip npm install --no-audit --no-fund onnxruntime-node >&2)
fi
