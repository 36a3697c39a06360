#!/bin/bash
# The bundled goldens provably come from the PyTorch reference: regenerate every manifest entry
# (all areas) into a scratch folder and require a match within each file's tolerance. Then make
# fresh layers goldens with configs/seeds that are NOT bundled and require `pro3d golden` to pass
# on them (make_golden works for any config, the engine for any shape).
# Needs: /usr/bin/python3 with torch; env P3D_CLI (ctest sets it), run from the repo root.
set -u
SRC=${P3D_SOURCE_DIR:-$(pwd)}
CLI=${P3D_CLI:?P3D_CLI must point at the pro3d binary}
PY=/usr/bin/python3
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }

# 1. Regenerate all bundled goldens and compare.
if ! $PY "$SRC/reference/make_golden.py" --bundled --out-dir "$TMP/regen" > "$TMP/regen.log" 2>&1; then
    tail -5 "$TMP/regen.log"
    fail "make_golden.py --bundled failed"
fi
if ! $PY "$SRC/reference/check_golden_match.py" --actual "$TMP/regen" > "$TMP/match.log" 2>&1; then
    cat "$TMP/match.log"
    fail "regenerated goldens differ from the bundled ones"
else
    tail -1 "$TMP/match.log"
fi

# 2. The checker itself can fail: a perturbed output, a changed config and a missing file.
f=layers_conv2d_3x3.safetensors
mkdir -p "$TMP/bad"
PYTHONPATH="$SRC/reference" $PY - "$TMP/regen/$f" "$TMP/bad/$f" <<'PYEOF'
import sys
from p3d_ref import st
t, m = st.load(sys.argv[1])
t["out/y"] = t["out/y"].copy()
t["out/y"].flat[5] += 1e-3
st.save(sys.argv[2], t, m)
PYEOF
if $PY "$SRC/reference/check_golden_match.py" --actual "$TMP/bad" --only "$f" > "$TMP/bad.log" 2>&1; then
    fail "checker accepted a perturbed out/y"
fi
grep -q "MISMATCH $f: out/y" "$TMP/bad.log" || fail "checker did not name the perturbed tensor: $(cat "$TMP/bad.log")"
rm -f "$TMP/bad/$f"
if $PY "$SRC/reference/check_golden_match.py" --actual "$TMP/bad" --only "$f" > "$TMP/bad.log" 2>&1; then
    fail "checker accepted a missing regenerated file"
fi
$PY "$SRC/reference/make_golden.py" --graph layers_conv2d --config '{"cout": 9}' --input-shape 1,4,9,11 \
    --out "$TMP/bad/$f" > /dev/null
if $PY "$SRC/reference/check_golden_match.py" --actual "$TMP/bad" --only "$f" > "$TMP/bad.log" 2>&1; then
    fail "checker accepted a golden made with another config"
fi
grep -q "metadata 'config' differs" "$TMP/bad.log" || fail "checker did not report the config: $(cat "$TMP/bad.log")"

# make_golden rejects a bad config with one line naming the key (not a traceback).
if $PY "$SRC/reference/make_golden.py" --graph layers_conv2d --config '{"groups": 3}' --out "$TMP/bad/g.safetensors" \
        > "$TMP/badcfg.log" 2>&1; then
    fail "make_golden accepted groups=3 for 4 input channels"
fi
grep -q "^make_golden: config key 'groups'" "$TMP/badcfg.log" || fail "make_golden bad-config message: $(cat "$TMP/badcfg.log")"

# 3. The reference ResNets have torchvision's parameter names and shapes.
(cd "$SRC/reference" && $PY -m p3d_ref.resnet) || fail "reference ResNet names differ from torchvision"

# 4. Fresh goldens: configs / shapes / seeds not among the bundled ones (one Python process);
# layers graphs and two ViT DINO ones (a x4 + x1 pyramid with two DINO extra levels, cls token and
# final norm; patch 8).
mkdir -p "$TMP/fresh"
PYTHONPATH="$SRC/reference" $PY - "$TMP/fresh" <<'PYEOF' || fail "making fresh goldens failed"
import sys
import make_golden
FRESH = [
    ("conv_g3_s3", "layers_conv2d", {"cout": 6, "kernel": [3, 2], "stride": 3, "padding": [1, 0], "groups": 3, "bn": True, "bn_eps": 0.01}, "2,9,10,7", 41),
    ("conv_wino", "layers_conv2d", {"cout": 19, "bias": False, "bn": True, "act": "relu", "residual": True}, "1,13,23,9", 42),
    ("deconv_s3", "layers_conv_transpose2d", {"cout": 4, "kernel": 5, "stride": 3, "padding": 2, "output_padding": 2, "groups": 2, "bn": True}, "2,6,4,3", 43),
    ("pool_k4", "layers_maxpool2d", {"kernel": 4, "stride": 3, "padding": 2, "ceil_mode": True}, "1,3,13,8", 44),
    ("avg_2x5", "layers_adaptive_avgpool2d", {"output_size": [2, 5]}, "1,4,11,13", 45),
    ("near_07", "layers_upsample_nearest", {"scale_factor": 0.7}, "1,2,13,9", 46),
    ("bil_size", "layers_upsample_bilinear", {"size": [17, 5], "scale_factor": None, "align_corners": True}, "2,2,6,9", 47),
    ("bil_sf", "layers_upsample_bilinear", {"scale_factor": 2.5}, "1,3,4,3", 48),
    ("linear_4d", "layers_linear", {"out": 37, "act": "relu"}, "2,2,3,29", 49),
    ("concat3", "layers_concat", {"channels": [2, 3]}, "1,1,4,2", 50),
    ("bottleneck_s2", "layers_bottleneck", {"planes": 3, "stride": 2, "downsample": True, "bn_eps": 0.001}, "2,5,7,8", 51),
    ("resnet50_w2", "layers_resnet", {"depth": 50, "base_width": 2, "stem_channels": 5}, "1,3,37,45", 52),
    ("resnet18_trunk", "layers_resnet", {"depth": 18, "base_width": 3, "num_stages": 2, "maxpool": False, "bn_eps": 0.001}, "1,7,20,24", 53),
    ("dino_vit_x4_none", "dino_vit", {"vit_scale_factors": [4.0, 1.0], "vit_top_block": "none", "vit_use_cls_token": True,
                                      "vit_final_norm": True, "vit_heads": 4, "vit_pretrain_grid": 6}, "1,3,48,160", 54),
    ("vit_p8", "dino_vit_backbone", {"vit_patch": 8, "vit_scale_factors": [1.0, 0.5]}, "1,3,40,56", 55),
]
for name, graph, cfg, shape, seed in FRESH:
    make_golden.make(graph, cfg, shape, seed, f"{sys.argv[1]}/{name}.safetensors")
PYEOF
if ! "$CLI" golden "$TMP"/fresh/*.safetensors > "$TMP/fresh.log" 2>&1; then
    cat "$TMP/fresh.log"
    fail "pro3d golden failed on fresh goldens"
fi
grep -q "^15 passed, 0 failed$" "$TMP/fresh.log" || fail "expected 15 fresh goldens to pass: $(tail -1 "$TMP/fresh.log")"

if [ $fails -eq 0 ]; then echo "golden_regen: all checks passed"; exit 0; fi
echo "golden_regen: $fails check(s) failed"
exit 1
