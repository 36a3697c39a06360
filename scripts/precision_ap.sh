#!/usr/bin/env bash
# The AP cost of reduced precision on the main job's held-out SynRoad frames (docs/precision.md):
# runs step 3 of scripts/demo.sh again (the bundled Pro3D-tiny prompted by DINO-tiny, the day /
# night priors demo.sh built) once per precision, and scores each run with pro3d eval (3D and BEV
# AP R40, all frames). Precisions this CPU cannot run (pro3d exits 4) are reported and skipped;
# pro3d detect's own output goes to DEMO_DIR/precision/<p>.log.
# usage: scripts/precision_ap.sh PRO3D_BINARY DEMO_DIR [PRECISION...]   (default: fp32 bf16 fp16;
#        DEMO_DIR: the OUT_DIR of a finished scripts/demo.sh or scripts/main.sh run; env
#        P3D_DEMO_THREADS as demo.sh). Outputs: DEMO_DIR/precision/<p>/ labels and metrics_<p>.json.
set -euo pipefail
P=$(realpath "${1:?usage: precision_ap.sh PRO3D_BINARY DEMO_DIR [PRECISION...]}")
OUT=$(realpath "${2:?usage: precision_ap.sh PRO3D_BINARY DEMO_DIR [PRECISION...]}")
shift 2
precs=("$@")
[ ${#precs[@]} -gt 0 ] || precs=(fp32 bf16 fp16)
W=$(cd "$(dirname "$0")/.." && pwd)/pro3d/weights
TH=()
[ -n "${P3D_DEMO_THREADS:-}" ] && TH=(--threads "$P3D_DEMO_THREADS")
for need in data lists prior; do
    [ -d "$OUT/$need" ] || { echo "precision_ap: $OUT/$need: not a finished demo.sh output (run scripts/main.sh)" >&2; exit 2; }
done
for p in "${precs[@]}"; do
    case $p in fp32 | bf16 | fp16 | fp16fma) ;; *) echo "precision_ap: unknown precision '$p'" >&2; exit 2 ;; esac
    dst=$OUT/precision/$p
    rm -rf "$dst" "$dst.log"
    mkdir -p "$dst"
    t0=$(date +%s)
    rc=0
    for l in "$OUT"/lists/cam*.txt; do
        k=$(basename "$l" .txt)
        "$P" detect --weights "$W/pro3d_tiny.safetensors" --detector2d "$W/dino_tiny.safetensors" \
            --prior "$OUT/prior/${k}_day.png" --prior-night "$OUT/prior/${k}_night.png" --list "$l" --out "$dst" \
            --precision "$p" -q "${TH[@]}" >>"$dst.log" 2>&1 || { rc=$?; break; }
    done
    if [ $rc -eq 4 ]; then
        echo "== $p: not supported by this build or CPU (pro3d exit 4: $(tail -n 1 "$dst.log")), skipped"
        continue
    fi
    [ $rc -eq 0 ] || { echo "precision_ap: pro3d detect --precision $p failed (exit $rc; $dst.log)" >&2; exit $rc; }
    echo "== $p: $(ls "$dst"/*.txt | wc -l) frames in $(($(date +%s) - t0)) s"
    "$P" eval --gt "$OUT/data" --pred "$dst" --json "$OUT/precision/metrics_$p.json" -q | tail -n +3
    "$P" eval --gt "$OUT/data" --pred "$dst" --metric bev -q | tail -n +3
done
