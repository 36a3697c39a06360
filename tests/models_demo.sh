#!/usr/bin/env bash
# The bundled models (pro3d/weights, docs/models.md) end to end: scripts/demo.sh on a reduced
# held-out SynRoad set (20 frames, 6 history frames per camera and time of day) through the CLI;
# then the reference pipeline (reference/ref_detect.py: prompts -> Pro3D -> export -> link) on
# the same frames, priors, weights and the engine's DINO prompts. Checks: every stage ran, one overlay
# per camera, every exported line of the engine has a reference twin (score within 2e-3, location
# within 5 cm) and back, except lines within 1e-3 above the 0.3 label cut (at most 1 %); 95 % of the
# twins of the same type; the 3D / BEV AP (loose set, every class and level) agree to 0.01 with
# the lines at the cut removed from both sides (reference/parity.py, docs/models.md "Engine vs
# reference"); the bundled Pro3D-tiny finds vehicles (3D moderate AP above a floor far below its
# model card); scripts/precision_ap.sh reruns the demo per precision (fp32 byte-identical to the demo).
set -euo pipefail
CLI=${P3D_CLI:?P3D_CLI not set}
SRC=${P3D_SOURCE_DIR:-.}
W=$SRC/pro3d/weights
T=${P3D_KEEP:-$(mktemp -d)}
mkdir -p "$T"
[ -n "${P3D_KEEP:-}" ] || trap 'rm -rf "$T"' EXIT
P3D_DEMO_FRAMES=20 P3D_DEMO_HISTORY=6 bash "$SRC/scripts/demo.sh" "$CLI" "$T/demo" >"$T/log.txt" 2>&1 ||
    { cat "$T/log.txt"; echo "models_demo: demo.sh failed"; exit 1; }
grep -q "^Vehicle" "$T/log.txt" || { cat "$T/log.txt"; echo "models_demo: no AP table"; exit 1; }
[ "$(ls "$T/demo/overlays" | wc -l)" -eq 10 ] || { echo "models_demo: expected 10 overlays"; exit 1; }
[ "$(ls "$T/demo/pred"/*.json | wc -l)" -eq 20 ] || { echo "models_demo: expected 20 JSON outputs"; exit 1; }
# The reference's 3D side takes the engine's prompts (the JSON's "prompts"): DINO's near-tied
# scores at the 0.3 cut may flip a detection between runtimes (docs/dino.md), and in joint fusion
# one prompt more or less changes every box of the frame. DINO itself: tests/dino_export.sh.
mkdir -p "$T/rlists"
for l in "$T"/demo/lists/cam*.txt; do
    k=$(basename "$l" .txt)
    while read -r img cal; do echo "$img $cal $T/demo/pred/$(basename "$img" .jpg).json"; done <"$l" >"$T/rlists/$k.txt"
    PYTHONPATH="$SRC/reference" /usr/bin/python3 "$SRC/reference/ref_detect.py" --weights "$W/pro3d_tiny.safetensors" \
        --prior "$T/demo/prior/${k}_day.png" --prior-night "$T/demo/prior/${k}_night.png" --list "$T/rlists/$k.txt" \
        --out "$T/ref"
done
# reference/parity.py: every line has a twin (score within 2e-3, location within 5 cm) except
# lines within 1e-3 above the 0.3 label cut (float-rounding flips, at most 1 %); the 18 3D / BEV AP
# values (loose set) agree to 0.01 with those lines taken out of both sides, and to 0.5 raw
PYTHONPATH="$SRC/reference" /usr/bin/python3 "$SRC/reference/parity.py" --cli "$CLI" --gt "$T/demo/data" \
    --eng "$T/demo/pred" --ref "$T/ref" --json "$T/parity.json" || { echo "models_demo: parity.py failed"; exit 1; }
/usr/bin/python3 - "$T/parity.json" <<'PY'
import json, sys
p = json.load(open(sys.argv[1]))
assert not p["lone"], f"{len(p['lone'])} lines without a twin away from the label cut: {p['lone'][:3]}"
assert len(p["at_cut"]) <= 0.01 * p["lines"], f"{len(p['at_cut'])} of {p['lines']} lines flip at the label cut"
assert p["same_type"] >= 0.95 * p["paired"], f"only {p['same_type']} of {p['paired']} twins of the same type"
assert p["max_diff_banded"] <= 0.01, f"engine AP differs from the reference's by {p['max_diff_banded']:.4f} (banded)"
assert p["max_diff_raw"] <= 0.5, f"engine AP differs from the reference's by {p['max_diff_raw']:.4f} (raw)"
car = p["engine"]["KITTI/Car_3D_moderate_loose"]
assert car >= 1.0, f"Pro3D-tiny vehicle 3D moderate AP {car:.2f} is below the floor 1"
print(f"models_demo: {p['paired']} of {p['lines']} lines with reference twins, {len(p['at_cut'])} at the cut; "
      f"max |AP engine - reference| {p['max_diff_banded']:.4f} banded, {p['max_diff_raw']:.4f} raw; "
      f"vehicle 3D moderate AP {car:.2f}")
PY
# scripts/precision_ap.sh on the same output: its fp32 run repeats the demo's labels byte for byte;
# bf16 (where this CPU runs it) labels every frame; bad arguments are one line and exit 2.
bash "$SRC/scripts/precision_ap.sh" "$CLI" "$T/demo" fp32 bf16 >"$T/prec.txt" 2>&1 ||
    { cat "$T/prec.txt"; echo "models_demo: precision_ap.sh failed"; exit 1; }
for f in "$T"/demo/pred/*.txt; do
    cmp -s "$f" "$T/demo/precision/fp32/$(basename "$f")" || { echo "models_demo: precision_ap fp32 differs: $f"; exit 1; }
done
grep -q "^== bf16: not supported" "$T/prec.txt" || [ "$(ls "$T/demo/precision/bf16"/*.txt | wc -l)" -eq 20 ] ||
    { cat "$T/prec.txt"; echo "models_demo: precision_ap bf16 did not label 20 frames"; exit 1; }
for bad in "$T/nothing fp32" "$T/demo fp8"; do
    rc=0
    # shellcheck disable=SC2086
    bash "$SRC/scripts/precision_ap.sh" "$CLI" $bad >"$T/bad.txt" 2>&1 || rc=$?
    [ $rc -eq 2 ] && [ "$(wc -l <"$T/bad.txt")" -eq 1 ] || { cat "$T/bad.txt"; echo "models_demo: precision_ap.sh $bad: exit $rc"; exit 1; }
done
echo "models_demo: OK"
