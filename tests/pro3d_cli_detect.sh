#!/usr/bin/env bash
# pro3d detect end to end on a tiny randomised Pro3D (scene prior, joint and per_prompt weights)
# exported by reference/p3d_ref/export_pro3d.py: the KITTI lines must match the PyTorch reference
# frame pipeline of tests/bevgeom/make_pro3d_case.py (Pillow preprocessing of frame + prior ->
# prompts clipped and mapped through the ida -> Pro3D -> export cut -> 2D <-> 3D link -> types),
# the JSON's per-object prompt / unsupported and the unlifted prompts exactly; 1 thread gives
# byte-identical files to 2.
set -euo pipefail
CLI=${P3D_CLI:?}
SRC=${P3D_SOURCE_DIR:-.}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
PYTHONPATH="$SRC/reference" /usr/bin/python3 "$SRC/tests/bevgeom/make_pro3d_case.py" "$T" >/dev/null
for m in joint pp; do
    for th in 2 1; do
        "$CLI" detect --weights "$T/tiny_$m.safetensors" --image "$T/000007.png" --calib "$T/intr.json,$T/l2c.json" \
            --prior "$T/prior.png" --prompts "$T/prompts.json" --out "$T/out_${m}_$th" --threads $th >/dev/null
    done
    /usr/bin/python3 - "$T/expected_$m.txt" "$T/expected_$m.json" "$T/out_${m}_2/000007.txt" \
        "$T/out_${m}_2/000007.json" "$m" <<'PY'
import json, sys
exp = [l.split() for l in open(sys.argv[1]) if l.strip()]
got = [l.split() for l in open(sys.argv[3]) if l.strip()]
ej, gj, m = json.load(open(sys.argv[2])), json.load(open(sys.argv[4])), sys.argv[5]
assert len(exp) > 0, "the test case has no expected lines"
assert len(got) == len(exp), f"{m}: {len(got)} lines, expected {len(exp)}"
for i, (g, e) in enumerate(zip(got, exp)):
    assert len(g) == 16 and g[:3] == e[:3], f"{m} line {i}: {g[:3]} vs {e[:3]}"
    for c in range(3, 16):
        a, b = float(g[c]), float(e[c])
        tol = 0.05 if 4 <= c <= 7 else 2e-3  # 2D box in pixels; the rest in m / rad / score
        assert abs(a - b) <= tol + 1e-3 * abs(b), f"{m} line {i} col {c}: {a} vs {b}"
objs = gj["objects"]
assert len(objs) == len(exp), f"{m}: {len(objs)} JSON objects, expected {len(exp)}"
assert [o["prompt"] for o in objs] == ej["prompt"], f"{m}: prompts {[o['prompt'] for o in objs]} vs {ej['prompt']}"
assert [bool(o["unsupported"]) for o in objs] == ej["unsupported"], \
    f"{m}: unsupported {[o['unsupported'] for o in objs]} vs {ej['unsupported']}"
assert sorted(gj["unlifted"]) == ej["unlifted"], f"{m}: unlifted {gj['unlifted']} vs {ej['unlifted']}"
assert gj["num_decoded"] == ej["num_decoded"], f"{m}: num_decoded {gj['num_decoded']} vs {ej['num_decoded']}"
for i, (o, e) in enumerate(zip(objs, ej["iou_2d"])):
    assert abs(o["iou_2d"] - e) <= 2e-3, f"{m} object {i}: iou_2d {o['iou_2d']} vs {e}"
gp = gj["prompts"]  # the prompts as the engine took them: clipped to the image
assert [p["class_id"] for p in gp] == [p["class_id"] for p in ej["prompts"]], f"{m}: prompt classes {gp}"
for p, e in zip(gp, ej["prompts"]):
    assert all(abs(a - b) <= 1e-4 for a, b in zip(p["box"], e["box"])), f"{m}: prompt box {p['box']} vs {e['box']}"
assert any(e["box"][0] == 0.0 for e in ej["prompts"]), "the case has no prompt clipped at the left border"
print(f"pro3d detect {m}: {len(got)} lines, links and unlifted match the reference")
PY
    cmp "$T/out_${m}_1/000007.txt" "$T/out_${m}_2/000007.txt"
    cmp "$T/out_${m}_1/000007.json" "$T/out_${m}_2/000007.json"
done
# Day / night priors: a frame darker than --night-luma takes --prior-night (output == a run with
# that prior alone, JSON names it), a brighter one --prior (output == the day-only run).
/usr/bin/python3 -c "import cv2; im = cv2.imread('$T/prior.png'); cv2.imwrite('$T/prior_dark.png', im // 4)"
D=(detect --weights "$T/tiny_joint.safetensors" --image "$T/000007.png" --calib "$T/intr.json,$T/l2c.json"
   --prompts "$T/prompts.json" --threads 2)
"$CLI" "${D[@]}" --prior "$T/prior_dark.png" --out "$T/dark" >/dev/null
"$CLI" "${D[@]}" --prior "$T/prior.png" --prior-night "$T/prior_dark.png" --night-luma 255 --out "$T/night" >/dev/null
"$CLI" "${D[@]}" --prior "$T/prior.png" --prior-night "$T/prior_dark.png" --night-luma 0 --out "$T/day" >/dev/null
cmp "$T/night/000007.txt" "$T/dark/000007.txt"
cmp "$T/day/000007.txt" "$T/out_joint_2/000007.txt"
cmp -s "$T/dark/000007.json" "$T/out_joint_2/000007.json" && { echo "FAIL: the dark prior changed nothing"; exit 1; }
# --winograd stored (U built at load; the small maps that per-call runs direct take Winograd too):
# the same objects as the default per-call run, every number within 1e-4 (relative, 1e-4 floor)
"$CLI" "${D[@]}" --prior "$T/prior.png" --winograd stored --out "$T/stored" >/dev/null
/usr/bin/python3 - "$T/stored/000007.json" "$T/out_joint_2/000007.json" <<'PY'
import json, sys
a, b = (json.load(open(f)) for f in sys.argv[1:3])
def walk(x, y, path):
    assert type(x) == type(y) or {type(x), type(y)} <= {int, float}, f"{path}: {x!r} vs {y!r}"
    if isinstance(x, dict):
        assert x.keys() == y.keys(), f"{path}: keys {sorted(x)} vs {sorted(y)}"
        for k in x: walk(x[k], y[k], f"{path}.{k}")
    elif isinstance(x, list):
        assert len(x) == len(y), f"{path}: {len(x)} vs {len(y)} items"
        for i, (u, v) in enumerate(zip(x, y)): walk(u, v, f"{path}[{i}]")
    elif isinstance(x, float):
        assert abs(x - y) <= 1e-4 * max(1.0, abs(y)), f"{path}: {x} vs {y}"
    elif not path.endswith("winograd"):
        assert x == y, f"{path}: {x!r} vs {y!r}"
walk(a, b, "json")
print(f"pro3d detect --winograd stored: {len(a['objects'])} objects within 1e-4 of per-call")
PY
grep -q '"prior": *"[^"]*prior_dark.png"' "$T/night/000007.json" || { echo "FAIL: night JSON does not name the night prior"; exit 1; }
grep -q '"prior": *"[^"]*/prior.png"' "$T/day/000007.json" || { echo "FAIL: day JSON does not name the day prior"; exit 1; }
echo "pro3d_cli_detect: OK"
