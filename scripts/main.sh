#!/usr/bin/env bash
# The main job on the bundled default: set up (Debian packages), build in Release, then run the
# engine on every bundled golden file and print the summary. Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh build native pro3d
./build/pro3d golden tests/golden/*.safetensors
