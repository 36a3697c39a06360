#!/usr/bin/env bash
# DINO end to end: a state dict spelled with the released key names (reference/p3d_ref/
# dino_released.py, wrapped as {"model": ...}) -> reference/export.py --dino -> pro3d detect2d on
# a PNG; the detections must equal the PyTorch reference's (same preprocessing: PIL bilinear
# resize by default, cv_linear as a config key; EXIF orientation ignored) as a set:
# box within 0.05 px, score within 1e-4, same class id and name. Then every class of malformed
# input (image, weights, config, flags) must exit 2 with one clear line.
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
 "dec_layers": 3, "dim_feedforward": 48, "num_queries": 40, "num_select": 30, "backbone_depth": 50,
 "backbone_width": 4, "gn_groups": 8, "dn_labelbook_size": 5, "resize_short": 72, "resize_max": 400,
 "class_names": ["car", "truck", "van", "bus", "person"]}'
# what export cannot infer from shapes
over='{"nheads": 4, "enc_points": 2, "dec_points": 3, "gn_groups": 8, "num_select": 30, "resize_short": 72,
 "resize_max": 400, "class_names": ["car", "truck", "van", "bus", "person"]}'

# one torch start-up for all inputs: wrapped + raw state dicts, an incomplete one, images
$py -m p3d_ref.dino_released make --config "$cfg" --seed 3 --wrap --out "$tmp/ckpt.pth" --raw-out "$tmp/raw.pth" \
  || bad "make state dict"
$py - "$tmp" <<'PY' || bad "write inputs"
import sys, cv2, torch, numpy as np
d = sys.argv[1]
sd = torch.load(f"{d}/raw.pth"); del sd["transformer.enc_output.bias"]; torch.save(sd, f"{d}/bad.pth")
r = np.random.default_rng(5); im = (r.random((150, 700, 3)) * 255).astype(np.uint8)
im[40:90, 100:300] = (30, 200, 90); cv2.imwrite(f"{d}/img.png", im)
from PIL import Image  # a JPEG tagged EXIF Orientation=6 (display rotated 90 degrees)
ex = Image.Exif(); ex[0x0112] = 6
Image.fromarray(np.ascontiguousarray(im[:, :, ::-1])).save(f"{d}/tagged.jpg", quality=95, exif=ex)
PY
$py "$src/reference/export.py" --dino "$tmp/ckpt.pth" --config "$over" --out "$tmp/w.safetensors" >/dev/null \
  || bad "export"
# a raw (unwrapped) state dict exports to the same file
$py "$src/reference/export.py" --dino "$tmp/raw.pth" --config "$over" --out "$tmp/w_raw.safetensors" >/dev/null
cmp -s "$tmp/w.safetensors" "$tmp/w_raw.safetensors" && ok || bad "raw and wrapped state dicts export differently"
# export: a state dict that does not fit the model fails naming the offending key
$py "$src/reference/export.py" --dino "$tmp/bad.pth" --config "$over" --out "$tmp/x.safetensors" >/dev/null 2>"$tmp/err"
[ $? -ne 0 ] && grep -q "transformer.enc_output.bias" "$tmp/err" && ok || bad "export of an incomplete state dict: $(head -c 300 "$tmp/err")"

# reference detections (all, and above a threshold it picks), then the engine with 2 and 1 threads
t=$($py -m p3d_ref.dino_released detect --pth "$tmp/ckpt.pth" --image "$tmp/img.png" --config "$over" \
      --out "$tmp/ref.json" --thresh-out "$tmp/ref_t.json") || bad "reference detect"
"$cli" detect2d --weights "$tmp/w.safetensors" --image "$tmp/img.png" --threads 2 --out "$tmp/eng.json" >/dev/null \
  && ok || bad "detect2d exit $?"
"$cli" detect2d --weights "$tmp/w.safetensors" --image "$tmp/img.png" --threads 1 --out "$tmp/eng1.json" >/dev/null \
  && ok || bad "detect2d --threads 1"
cmp -s "$tmp/eng.json" "$tmp/eng1.json" && ok || bad "1- and 2-thread outputs differ"
$py -m p3d_ref.dino_released compare "$tmp/ref.json" "$tmp/eng.json" && ok || bad "engine != reference"
"$cli" detect2d --weights "$tmp/w.safetensors" --image "$tmp/img.png" --score-thresh "$t" --out "$tmp/eng_t.json" >/dev/null
$py -m p3d_ref.dino_released compare "$tmp/ref_t.json" "$tmp/eng_t.json" >/dev/null && ok || bad "--score-thresh $t: sets differ"
$py -c "import json, sys; d = json.load(open('$tmp/eng_t.json'))['detections']; n = json.load(open('$tmp/eng.json'))['detections'];
sys.exit(0 if 0 < len(d) < len(n) and all(x['score'] >= $t for x in d) else 1)" && ok || bad "score-thresh did not filter"

# EXIF orientation: pixels as stored by default (as PIL's Image.open), engine == reference; the
# tag applied with --exif-rotate (stored 700 wide x 150 high; rotated 150 wide x 700 high)
$py -m p3d_ref.dino_released detect --pth "$tmp/ckpt.pth" --image "$tmp/tagged.jpg" --config "$over" \
    --out "$tmp/ref_x.json" >/dev/null || bad "reference detect on the tagged JPEG"
"$cli" detect2d --weights "$tmp/w.safetensors" --image "$tmp/tagged.jpg" --out "$tmp/eng_x.json" >/dev/null \
  && ok || bad "detect2d on the tagged JPEG"
$py -m p3d_ref.dino_released compare "$tmp/ref_x.json" "$tmp/eng_x.json" >/dev/null && ok || bad "tagged JPEG: engine != reference"
"$cli" detect2d --weights "$tmp/w.safetensors" --image "$tmp/tagged.jpg" --exif-rotate --out "$tmp/eng_xr.json" >/dev/null \
  && ok || bad "detect2d --exif-rotate"
$py -c "import json, sys; a = json.load(open('$tmp/eng_x.json')); b = json.load(open('$tmp/eng_xr.json'))
sys.exit(0 if (a['width'], a['height'], b['width'], b['height']) == (700, 150, 150, 700) else 1)" \
  && ok || bad "tagged JPEG sizes: want 700x150 as stored and 150x700 with --exif-rotate"
# the resize filter is a config key: cv_linear (export --config) also matches the reference
over_cv=$($py -c "import json, sys; d = json.loads(sys.argv[1]); d['resize'] = 'cv_linear'; print(json.dumps(d))" "$over")
$py "$src/reference/export.py" --dino "$tmp/ckpt.pth" --config "$over_cv" --out "$tmp/w_cv.safetensors" >/dev/null \
  || bad "export resize=cv_linear"
$py -m p3d_ref.dino_released detect --pth "$tmp/ckpt.pth" --image "$tmp/img.png" --config "$over_cv" \
    --out "$tmp/ref_cv.json" >/dev/null || bad "reference detect cv_linear"
"$cli" detect2d --weights "$tmp/w_cv.safetensors" --image "$tmp/img.png" --out "$tmp/eng_cv.json" >/dev/null \
  && ok || bad "detect2d cv_linear"
$py -m p3d_ref.dino_released compare "$tmp/ref_cv.json" "$tmp/eng_cv.json" >/dev/null && ok || bad "cv_linear: engine != reference"
cmp -s "$tmp/eng.json" "$tmp/eng_cv.json" && bad "resize=cv_linear gave the same detections as pil_bilinear" || ok

# ---- malformed input: exit 2, one line on stderr naming the problem
expect2() {  # expect2 NAME PATTERN CMD...
  local name=$1 pat=$2; shift 2
  "$@" >/dev/null 2>"$tmp/err"; local rc=$?
  if [ $rc -ne 2 ]; then bad "$name: exit $rc (want 2): $(head -c 300 "$tmp/err")"
  elif [ "$(wc -l <"$tmp/err")" -ne 1 ]; then bad "$name: stderr not one line: $(cat "$tmp/err")"
  elif ! grep -q -- "$pat" "$tmp/err"; then bad "$name: message lacks '$pat': $(cat "$tmp/err")"
  else ok; fi
}
W="$tmp/w.safetensors"
expect2 "missing image" "nope.png: image file not found" "$cli" detect2d --weights "$W" --image "$tmp/nope.png" --out "$tmp/o.json"
head -c 300 "$tmp/img.png" >"$tmp/trunc.png"
expect2 "truncated image" "trunc.png: cannot decode image" "$cli" detect2d --weights "$W" --image "$tmp/trunc.png" --out "$tmp/o.json"
echo "not an image" >"$tmp/text.jpg"
expect2 "text as image" "text.jpg: cannot decode image" "$cli" detect2d --weights "$W" --image "$tmp/text.jpg" --out "$tmp/o.json"
expect2 "missing weights" "nope.safetensors" "$cli" detect2d --weights "$tmp/nope.safetensors" --image "$tmp/img.png" --out "$tmp/o.json"
head -c 1000 "$W" >"$tmp/trunc.safetensors"
expect2 "truncated weights" "trunc.safetensors" "$cli" detect2d --weights "$tmp/trunc.safetensors" --image "$tmp/img.png" --out "$tmp/o.json"
expect2 "bad score-thresh" "score-thresh" "$cli" detect2d --weights "$W" --image "$tmp/img.png" --score-thresh 1.5 --out "$tmp/o.json"
expect2 "unwritable out" "cannot write" "$cli" detect2d --weights "$W" --image "$tmp/img.png" --out "$tmp/no/dir/o.json"
# weights files altered in Python: config problems, wrong graph, wrong/missing/extra/mismatched tensors
$py - "$W" "$tmp" <<'PY'
import json, sys
import numpy as np
from p3d_ref import st
t, meta = st.load(sys.argv[1]); d = sys.argv[2]
cfg = json.loads(meta["config"])
def save(name, tensors=None, **m):
    mm = dict(meta); mm.update(m); st.save(f"{d}/{name}.safetensors", tensors if tensors is not None else t, mm)
c = dict(cfg); del c["num_queries"]; save("cfg_missing", config=json.dumps(c))
save("cfg_notjson", config="{not json")
c = dict(cfg); c["d_model"] = 30; save("cfg_heads", config=json.dumps(c))
c = dict(cfg); c["class_names"] = ["a"]; save("cfg_names", config=json.dumps(c))
c = dict(cfg); c["std"] = [0.2, 0.0, 0.2]; save("cfg_std", config=json.dumps(c))
c = dict(cfg); c["num_queries"] = 100000; save("cfg_queries", config=json.dumps(c))
c = dict(cfg); c["resize_short"] = 8; c["resize_max"] = 8; save("cfg_tiny", config=json.dumps(c))
save("graph_bev", graph="bevheight")
u = dict(t); u["transformer.level_embed"] = np.zeros((3, 32), np.float32); save("w_shape", u)
u = dict(t); del u["transformer.decoder.norm.weight"]; save("w_missing", u)
u = dict(t); u["extra.weight"] = np.zeros(3, np.float32); save("w_extra", u)
u = dict(t); u["class_embed.2.weight"] = t["class_embed.0.weight"] + 1; u["class_embed.2.bias"] = t["class_embed.0.bias"]; save("w_dup", u)
PY
I="$tmp/img.png"
expect2 "config missing key" "missing key 'num_queries'" "$cli" detect2d --weights "$tmp/cfg_missing.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "config not JSON" "config" "$cli" detect2d --weights "$tmp/cfg_notjson.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "config d_model/heads" "not divisible by nheads" "$cli" detect2d --weights "$tmp/cfg_heads.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "config class_names" "class_names" "$cli" detect2d --weights "$tmp/cfg_names.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "config std 0" "'std'\[1\]" "$cli" detect2d --weights "$tmp/cfg_std.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "queries vs tensor" "tgt_embed" "$cli" detect2d --weights "$tmp/cfg_queries.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "wrong graph" "expected 'dino'" "$cli" detect2d --weights "$tmp/graph_bev.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "tensor shape" "level_embed': shape" "$cli" detect2d --weights "$tmp/w_shape.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "tensor missing" "decoder.norm.weight': missing" "$cli" detect2d --weights "$tmp/w_missing.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "tensor unused" "not used by the model: 'extra.weight'" "$cli" detect2d --weights "$tmp/w_extra.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "shared head differs" "class_embed.2.weight': differs" "$cli" detect2d --weights "$tmp/w_dup.safetensors" --image "$I" --out "$tmp/o.json"
expect2 "too few tokens" "fewer than num_queries" "$cli" detect2d --weights "$tmp/cfg_tiny.safetensors" --image "$I" --out "$tmp/o.json"

echo "dino_export: $pass passed, $fail failed"
[ $fail -eq 0 ]
