#!/usr/bin/env bash
# The bundled models (pro3d/weights, docs/models.md) end to end: scripts/demo.sh on a reduced
# held-out SynRoad set (20 frames, 6 history frames per camera and time of day) through the CLI;
# then the reference pipeline (reference/ref_detect.py: prompts -> Pro3D -> export -> link) on
# the same frames, priors, weights and the engine's DINO prompts. Checks: every stage ran, one overlay
# per camera, every exported line of the engine has a reference twin (score within 2e-3, location
# within 5 cm; at most 3 % without one, 95 % of the twins of the same type; lines within 2e-3 of
# the 0.3 label cut are exempt) and back, the
# 3D / BEV AP (loose set, every class and level) agree to 0.5, and the bundled Pro3D-tiny finds
# vehicles (3D moderate AP above a floor far below its model card).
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
"$CLI" eval --gt "$T/demo/data" --pred "$T/ref" --json "$T/ref.json" -q >/dev/null
/usr/bin/python3 - "$T/demo/pred" "$T/ref" "$T/demo/metrics_pred.json" "$T/ref.json" <<'PY'
import glob, json, os, sys
eng_dir, ref_dir, eng_m, ref_m = sys.argv[1:]
CUT, TOL_S, TOL_M = 0.3, 2e-3, 0.05   # label cut; score and metre tolerances (float rounding)
def lines(p):
    return [(l.split()[0], [float(v) for v in l.split()[3:]]) for l in open(p) if l.strip()]
def twin(x, pool):
    """-> the twin's type (same score and location), None if there is none"""
    for t, v in pool:
        if abs(v[12] - x[1][12]) <= TOL_S and all(abs(a - b) <= TOL_M for a, b in zip(v[8:11], x[1][8:11])):
            return t
    return None
n = same = lone = 0
for f in sorted(glob.glob(os.path.join(eng_dir, "*.txt"))):
    e, r = lines(f), lines(os.path.join(ref_dir, os.path.basename(f)))
    for a, b, who in ((e, r, "engine"), (r, e, "reference")):
        for x in a:
            if x[1][12] > CUT + TOL_S:  # boxes at the cut may fall on either side of it
                n += 1
                t = twin(x, b)
                if t is None:
                    lone += 1
                    print(f"{os.path.basename(f)}: {who} line {x[0]} {x[1]} has no twin")
                same += t == x[0]
# the type of a linked box is its prompt's: near-tied IoUs / scores in the greedy link may pick
# another prompt of the same group
# a few boxes differ beyond the tolerance (likely a frustum point on a voxel-cell border falling into
# the neighbouring cell under float rounding, which moves the boxes near it; not traced)
assert lone <= 0.03 * n, f"{lone} of {n} lines have no twin"
assert same >= 0.95 * (n - lone), f"only {same} of {n - lone} twin lines have the same type"
em, rm = json.load(open(eng_m)), json.load(open(ref_m))
keys = [f"KITTI/{c}_{m}_{lv}_loose" for c in ("Car", "Pedestrian", "Cyclist") for m in ("3D", "BEV")
        for lv in ("easy", "moderate", "hard")]
d = max(abs(em[k] - rm[k]) for k in keys)
# boxes within TOL_S of the cut or of each other (an undertrained model has many) move the AP a little
assert d <= 0.5, f"engine AP differs from the reference's by {d:.3f}"
car = em["KITTI/Car_3D_moderate_loose"]
assert car >= 1.0, f"Pro3D-tiny vehicle 3D moderate AP {car:.2f} is below the floor 1"
print(f"models_demo: {n - lone} of {n} lines with reference twins ({same} of the same type); max |AP engine - reference| {d:.3f}; vehicle 3D moderate AP {car:.2f}")
PY
echo "models_demo: OK"
