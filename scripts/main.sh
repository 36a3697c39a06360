#!/usr/bin/env bash
# The main job on the bundled default: set up (Debian packages), build in Release, then detect 3D
# boxes with the bundled Pro3D-tiny (prompted by its DINO-tiny) on held-out SynRoad frames
# rendered here, write the overlays and the JSON, and print the AP tables (scripts/demo.sh,
# docs/models.md). Outputs in out/main (P3D_MAIN_OUT). Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh build native pro3d
bash scripts/demo.sh build/pro3d "${P3D_MAIN_OUT:-out/main}"
