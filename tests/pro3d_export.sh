#!/bin/bash
# reference/export.py --pro3d: a Lightning checkpoint and a plain state dict of a random tiny
# Pro3D export to the same weights file, whose tensors are the model's state dict under the
# pro3d golden's names (a bundled pro3d golden's weights load into the model the exported config
# builds), metadata graph = pro3d and the full config; structural keys are read from the
# checkpoint; a missing tensor, a wrong --config and a non-checkpoint exit non-zero with one
# "export:" line. Needs /usr/bin/python3 with torch; run from the repo root.
set -u
SRC=${P3D_SOURCE_DIR:-$(pwd)}
PY=/usr/bin/python3
export PYTHONPATH="$SRC/reference"
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }

# a random tiny model (use_prior false, linear PE, id token: all read back from the weights)
$PY - "$TMP" <<'PYEOF' || fail "making checkpoints failed"
import sys
import torch
from p3d_ref import pro3d_model as pm
cfg = pm.make_config({"preset": "pro3d_tiny", "use_prior": False, "prompt_pe": "linear", "class_token": "id",
                      "fusion_mlp": 24, "bev_conv_out": 6})
m = pm.randomize_(pm.Pro3D(cfg), 4)
sd = m.state_dict()
torch.save({"state_dict": {"model." + k: v for k, v in sd.items()}, "epoch": 3}, f"{sys.argv[1]}/lightning.ckpt")
torch.save(sd, f"{sys.argv[1]}/plain.pth")
bad = dict(sd)
del bad["fusion.norm4.bias"]
torch.save(bad, f"{sys.argv[1]}/missing.pth")
torch.save(sd, f"{sys.argv[1]}/ref.pth")
PYEOF
cfg='{"preset": "pro3d_tiny"}'
for f in lightning.ckpt plain.pth; do
    $PY "$SRC/reference/export.py" --pro3d "$TMP/$f" --config "$cfg" --out "$TMP/$f.safetensors" > /dev/null \
        || fail "export of $f failed"
done
cmp -s "$TMP/lightning.ckpt.safetensors" "$TMP/plain.pth.safetensors" || fail "Lightning and plain exports differ"

$PY - "$TMP" "$SRC/tests/golden" <<'PYEOF' || fail "exported file check failed"
import json, sys
import numpy as np
import torch
from p3d_ref import pro3d_model as pm, st
t, meta = st.load(f"{sys.argv[1]}/plain.pth.safetensors")
sd = torch.load(f"{sys.argv[1]}/ref.pth")
assert meta["graph"] == "pro3d", meta["graph"]
cfg = json.loads(meta["config"])
assert cfg == pm.make_config(dict(cfg)), "config is not a full Pro3DConfig"
for k in ("use_prior", "prompt_pe", "class_token", "fusion_mlp", "bev_conv_out"):
    print(f"  inferred {k} = {cfg[k]}")
assert (cfg["use_prior"], cfg["prompt_pe"], cfg["class_token"], cfg["fusion_mlp"], cfg["bev_conv_out"]) == \
    (False, "linear", "id", 24, 6), "structural keys not read from the checkpoint"
assert set(t) == set(sd), f"names differ: {sorted(set(t) ^ set(sd))[:5]}"
for k, v in sd.items():  # (st writes 0-dim tensors as [1])
    assert t[k].size == v.numel() and np.array_equal(t[k].reshape(v.shape), v.numpy()), f"{k} differs"
# a bundled pro3d golden: its weights (everything but in/ out/) are a state dict of its config
gt, gm = st.load(f"{sys.argv[2]}/pro3d_noprior_fpn_appearance.safetensors")
gcfg = json.loads(gm["config"])
shape = [int(v) for v in gm["input_shape"].split(",")]
mc = {k: v for k, v in gcfg.items() if k in pm.PRO3D_TINY}
mc.update(preset="pro3d_tiny", final_h=shape[2], final_w=shape[3])
model = pm.Pro3D(pm.make_config(mc))
want = model.state_dict()
w = {k: torch.from_numpy(v).reshape(want[k].shape) if k in want else torch.from_numpy(v)
     for k, v in gt.items() if not k.startswith(("in/", "out/"))}
model.load_state_dict(w, strict=True)
print(f"  export: {len(t)} tensors match; golden weights load strictly ({len(w)} tensors)")
PYEOF

expect_fail() {  # expect_fail NAME SUBSTRING ARGS...
    local name=$1 msg=$2; shift 2
    if $PY "$SRC/reference/export.py" "$@" --out "$TMP/x.safetensors" > "$TMP/out" 2> "$TMP/err"; then
        fail "$name: export succeeded"
    elif [ "$(wc -l < "$TMP/err")" -ne 1 ] || ! grep -q "^export: .*$msg" "$TMP/err"; then
        fail "$name: wanted one 'export: ...$msg' line, got: $(cat "$TMP/err")"
    fi
}
expect_fail "missing tensor" "fusion.norm4.bias" --pro3d "$TMP/missing.pth" --config "$cfg"
expect_fail "wrong config" "does not match the Pro3D config" --pro3d "$TMP/plain.pth" --config '{"preset": "pro3d_tiny", "img_neck_out": 8}'
expect_fail "bad config value" "config key 'fusion_mode'" --pro3d "$TMP/plain.pth" --config '{"preset": "pro3d_tiny", "fusion_mode": "both"}'
expect_fail "buffer mismatch" "buffer 'backbone.frustum'" --pro3d "$TMP/plain.pth" --config '{"preset": "pro3d_tiny", "d_bound": [-2.5, 0.0, 12]}'
echo "not a checkpoint" > "$TMP/junk.pth"
expect_fail "not a checkpoint" "not a PyTorch checkpoint" --pro3d "$TMP/junk.pth"

if [ $fails -eq 0 ]; then echo "pro3d_export: all checks passed"; exit 0; fi
echo "pro3d_export: $fails check(s) failed"
exit 1
