#!/usr/bin/env bash
# The bundled models (pro3d/weights, docs/models.md) end to end: scripts/demo.sh on a reduced
# held-out SynRoad set (20 frames, 6 history frames per camera and time of day) through the CLI;
# then the reference pipeline (reference/ref_detect.py: PyTorch DINO -> prompts -> Pro3D ->
# export -> link) on the same frames, priors and weights. Checks: every stage ran, one overlay
# per camera, the engine's 3D / BEV AP (loose set, every class and level) equals the reference's
# to 0.01, and the bundled Pro3D-tiny finds vehicles (3D moderate AP above a floor far below its
# model card, so a broken model or pipeline fails while seed-level noise cannot).
set -euo pipefail
CLI=${P3D_CLI:?P3D_CLI not set}
SRC=${P3D_SOURCE_DIR:-.}
W=$SRC/pro3d/weights
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
P3D_DEMO_FRAMES=20 P3D_DEMO_HISTORY=6 bash "$SRC/scripts/demo.sh" "$CLI" "$T/demo" >"$T/log.txt" 2>&1 ||
    { cat "$T/log.txt"; echo "models_demo: demo.sh failed"; exit 1; }
grep -q "^Vehicle" "$T/log.txt" || { cat "$T/log.txt"; echo "models_demo: no AP table"; exit 1; }
[ "$(ls "$T/demo/overlays" | wc -l)" -eq 10 ] || { echo "models_demo: expected 10 overlays"; exit 1; }
[ "$(ls "$T/demo/pred"/*.json | wc -l)" -eq 20 ] || { echo "models_demo: expected 20 JSON outputs"; exit 1; }
for l in "$T"/demo/lists/cam*.txt; do
    k=$(basename "$l" .txt)
    PYTHONPATH="$SRC/reference" /usr/bin/python3 "$SRC/reference/ref_detect.py" --weights "$W/pro3d_tiny.safetensors" \
        --detector2d "$W/dino_tiny.safetensors" --prior "$T/demo/prior/${k}_day.png" \
        --prior-night "$T/demo/prior/${k}_night.png" --list "$l" --out "$T/ref"
done
"$CLI" eval --gt "$T/demo/data" --pred "$T/ref" --json "$T/ref.json" -q >/dev/null
/usr/bin/python3 - "$T/demo/metrics_pred.json" "$T/ref.json" <<'PY'
import json, sys
eng, ref = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
bad = []
for c in ("Car", "Pedestrian", "Cyclist"):
    for m in ("3D", "BEV"):
        for lv in ("easy", "moderate", "hard"):
            k = f"KITTI/{c}_{m}_{lv}_loose"
            if abs(eng[k] - ref[k]) > 0.01:
                bad.append(f"{k}: engine {eng[k]:.4f} reference {ref[k]:.4f}")
assert not bad, "engine AP differs from the reference's: " + "; ".join(bad)
car = eng["KITTI/Car_3D_moderate_loose"]
assert car >= 5.0, f"Pro3D-tiny vehicle 3D moderate AP {car:.2f} is below the floor 5"
print(f"models_demo: engine AP == reference AP (18 values); vehicle 3D moderate AP {car:.2f}")
PY
echo "models_demo: OK"
