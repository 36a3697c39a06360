#!/usr/bin/env bash
# DINO with the ViT backbone end to end: a state dict spelled with the ViT key names
# (reference/p3d_ref/dino_released.py vit_shapes, independent of p3d_ref/vit.py) -> export.py --dino
# (the ViT sizes inferred from the shapes) -> pro3d detect2d == the PyTorch reference's detections
# (as a set, box within 0.05 px, score within 1e-4), 1 and 2 threads byte-identical. Then bad
# configurations exit 2 with one line: an image whose network input is not a multiple of the patch
# size, vit_dim / vit_use_cls_token / vit_mlp_dim / vit_pretrain_grid that do not fit the tensors,
# a bad vit key.
set -u
cli=${P3D_CLI:-build/pro3d}
src=${P3D_SOURCE_DIR:-.}
py=/usr/bin/python3
export PYTHONPATH="$src/reference"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail=0; pass=0
ok() { pass=$((pass+1)); }
bad() { echo "FAIL $*"; fail=$((fail+1)); }

cfg='{"num_classes": 5, "d_model": 32, "nheads": 4, "enc_points": 2, "dec_points": 3, "enc_layers": 2,
 "dec_layers": 2, "dim_feedforward": 48, "num_queries": 40, "num_select": 30, "gn_groups": 8,
 "dn_labelbook_size": 5, "resize_short": 64, "resize_max": 400, "backbone": "vit", "vit_dim": 48,
 "vit_depth": 2, "vit_heads": 3, "vit_mlp_dim": 96, "vit_pretrain_grid": 5, "vit_sfp_channels": 32,
 "vit_use_cls_token": true, "class_names": ["car", "truck", "van", "bus", "person"]}'
# what export cannot infer from shapes
over='{"nheads": 4, "enc_points": 2, "dec_points": 3, "gn_groups": 8, "num_select": 30, "resize_short": 64,
 "resize_max": 400, "vit_heads": 3, "class_names": ["car", "truck", "van", "bus", "person"]}'

$py -m p3d_ref.dino_released make --config "$cfg" --seed 4 --wrap --out "$tmp/ckpt.pth" || bad "make state dict"
$py - "$tmp" <<'PY' || bad "write images"
import sys, cv2, numpy as np
d = sys.argv[1]
r = np.random.default_rng(6)
im = (r.random((120, 480, 3)) * 255).astype(np.uint8)  # -> 64 x 256: multiples of 16
im[30:80, 100:260] = (30, 200, 90); cv2.imwrite(f"{d}/img.png", im)
cv2.imwrite(f"{d}/odd.png", (r.random((150, 700, 3)) * 255).astype(np.uint8))  # -> 64 x 298
PY
$py "$src/reference/export.py" --dino "$tmp/ckpt.pth" --config "$over" --out "$tmp/w.safetensors" >/dev/null \
  || bad "export"
$py -c "import json, sys; from p3d_ref import st; c = json.loads(st.load('$tmp/w.safetensors')[1]['config'])
want = dict(backbone='vit', vit_dim=48, vit_depth=2, vit_mlp_dim=96, vit_pretrain_grid=5, vit_use_cls_token=True,
            vit_final_norm=False, vit_scale_factors=[2.0, 1.0, 0.5], vit_top_block='maxpool', vit_sfp_channels=32)
bad = {k: (c.get(k), v) for k, v in want.items() if c.get(k) != v}
sys.exit('inferred config differs: %s' % bad if bad else 0)" && ok || bad "export's inferred ViT config"

$py -m p3d_ref.dino_released detect --pth "$tmp/ckpt.pth" --image "$tmp/img.png" --config "$over" \
    --out "$tmp/ref.json" >/dev/null || bad "reference detect"
"$cli" detect2d --weights "$tmp/w.safetensors" --image "$tmp/img.png" --threads 2 --out "$tmp/eng.json" >/dev/null \
  && ok || bad "detect2d exit $?"
"$cli" detect2d --weights "$tmp/w.safetensors" --image "$tmp/img.png" --threads 1 --out "$tmp/eng1.json" >/dev/null \
  && ok || bad "detect2d --threads 1"
cmp -s "$tmp/eng.json" "$tmp/eng1.json" && ok || bad "1- and 2-thread outputs differ"
$py -m p3d_ref.dino_released compare "$tmp/ref.json" "$tmp/eng.json" && ok || bad "engine != reference"

expect2() {  # expect2 NAME PATTERN CMD...
  local name=$1 pat=$2; shift 2
  "$@" >/dev/null 2>"$tmp/err"; local rc=$?
  if [ $rc -ne 2 ]; then bad "$name: exit $rc (want 2): $(head -c 300 "$tmp/err")"
  elif [ "$(wc -l <"$tmp/err")" -ne 1 ]; then bad "$name: stderr not one line: $(cat "$tmp/err")"
  elif ! grep -q -- "$pat" "$tmp/err"; then bad "$name: message lacks '$pat': $(cat "$tmp/err")"
  else ok; fi
}
W="$tmp/w.safetensors"
expect2 "input not a multiple of 16" "256x298\|64x298.*not a multiple of the ViT patch size 16" \
  "$cli" detect2d --weights "$W" --image "$tmp/odd.png" --out "$tmp/o.json"
$py - "$W" "$tmp" <<'PY'
import json, sys
from p3d_ref import st
t, meta = st.load(sys.argv[1]); d = sys.argv[2]
cfg = json.loads(meta["config"])
def save(name, **kv):
    c = dict(cfg); c.update(kv); mm = dict(meta); mm["config"] = json.dumps(c); st.save(f"{d}/{name}.safetensors", t, mm)
save("dim", vit_dim=96, vit_heads=3)
save("nocls", vit_use_cls_token=False)
save("mlp", vit_mlp_dim=192)
save("grid", vit_pretrain_grid=14)
save("heads", vit_heads=5)
save("scales", vit_scale_factors=[0.5, 1.0])
save("top", vit_top_block="none")
c = dict(cfg); del c["vit_depth"]; mm = dict(meta); mm["config"] = json.dumps(c); st.save(f"{d}/nodepth.safetensors", t, mm)
PY
I="$tmp/img.png"
expect2 "vit_dim vs weights" "patch_embed.proj.weight': shape" "$cli" detect2d --weights "$tmp/dim.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "cls token not in config" "not used by the model: 'backbone.0.net.cls_token'" "$cli" detect2d --weights "$tmp/nocls.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "vit_mlp_dim vs weights" "fc1.weight': shape" "$cli" detect2d --weights "$tmp/mlp.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "vit_pretrain_grid vs table" "pos_embed': shape" "$cli" detect2d --weights "$tmp/grid.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "vit_heads" "vit_dim 48 is not divisible by vit_heads 5" "$cli" detect2d --weights "$tmp/heads.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "vit_scale_factors order" "strictly decreasing" "$cli" detect2d --weights "$tmp/scales.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "vit_top_block vs input_proj" "input_proj.3.0.weight': shape" "$cli" detect2d --weights "$tmp/top.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "missing vit key" "missing key 'vit_depth'" "$cli" detect2d --weights "$tmp/nodepth.safetensors" --image "$I" --out "$tmp/o.json"

echo "dino_vit_export: $pass passed, $fail failed"
[ $fail -eq 0 ]
