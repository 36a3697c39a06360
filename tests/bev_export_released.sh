#!/usr/bin/env bash
# Released-checkpoint export (issue 5 item 2): Lightning checkpoints with EXACTLY the released
# BEVHeight key names and shapes (R101: 1167 entries, R50: 861; random weights) are exported by
# reference/export.py --ckpt, the file is checked against the checkpoint (names, shapes, values,
# metadata), and the ENGINE run on the exported file must equal the reference run on the
# checkpoint at every stage (R101; the R50 file is checked against its checkpoint). The engine run uses a small input (128x256) and a 64x64 BEV to stay
# fast: every weight keeps its released shape, only the frustum buffer (which depends on the input
# size) and the voxel buffers' values differ. Malformed checkpoints exit non-zero with one line.
set -euo pipefail
cd "${P3D_SOURCE_DIR:-$(dirname "$0")/..}"
CLI="${P3D_CLI:-build/pro3d}"
PY="env PYTHONPATH=$PWD/reference /usr/bin/python3"
T=$(mktemp -d -p "$([ -d /dev/shm ] && echo /dev/shm || echo /tmp)")
trap 'rm -rf "$T"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

SMALL='{"final_h": 128, "final_w": 256, "x_bound": [0.0, 102.4, 1.6], "y_bound": [-51.2, 51.2, 1.6], "coder_voxel_size": [0.4, 0.4]}'
TINY='{"img_base_width": 4, "img_neck_out": 8, "final_h": 64, "final_w": 128, "x_bound": [0.0, 51.2, 3.2], "y_bound": [-25.6, 25.6, 3.2], "d_bound": [-2.0, 0.0, 12], "height_mid": 16, "context_channels": 8, "bev_base": 8, "bev_neck_out": 8, "share_conv": 8, "head_conv": 8}'
CAM='{"focal": 360.0, "cam_pitch_deg": 12.0, "cam_height": 6.0, "cam_yaw_deg": 3.0}'

# 1. both released configs at the released resolution (frustum 90x54x96): counts and shapes
$PY reference/p3d_ref/bev_export_check.py released

# 2. R101 (1167 entries) and R50 (861): export, file == checkpoint; R101: engine == reference
for preset in r101_256x256 r50_128x128; do
    cfg=$($PY -c "import json,sys; c=json.loads(sys.argv[1]); c['preset']='$preset'; print(json.dumps(c))" "$SMALL")
    $PY reference/p3d_ref/bev_export_check.py ckpt --preset $preset --config "$SMALL" --calibrate --camera "$CAM" \
        --seed 2 --out "$T/s.ckpt"
    $PY reference/export.py --ckpt "$T/s.ckpt" --config "$cfg" --out "$T/s.safetensors" >/dev/null
    $PY reference/p3d_ref/bev_export_check.py verify --ckpt "$T/s.ckpt" --weights "$T/s.safetensors"
    "$CLI" inspect "$T/s.safetensors" | grep -q bevheight || fail "inspect does not show graph bevheight"
    [ $preset = r101_256x256 ] || continue
    $PY reference/p3d_ref/bev_export_check.py golden --ckpt "$T/s.ckpt" --weights "$T/s.safetensors" --config "$cfg" \
        --camera "$CAM" --seed 3 --out "$T/g.safetensors"
    out=$("$CLI" golden --threads 2 "$T/g.safetensors") || { echo "$out"; fail "$preset: engine != reference"; }
    echo "$out" | grep -q "1 passed, 0 failed" || { echo "$out"; fail "$preset: golden did not pass"; }
    n=$(echo "$out" | grep -c PASS)
    [ "$n" -ge 30 ] || { echo "$out"; fail "$preset: only $n outputs compared"; }
    echo "$preset: engine == reference on the exported file ($n outputs)"
    rm -f "$T/s.ckpt" "$T/s.safetensors" "$T/g.safetensors"
done

# 3. malformed inputs: one line, non-zero exit
expect_err() {  # expect_err "<pattern>" cmd...
    local pat="$1"; shift
    set +e; err=$("$@" 2>&1 >/dev/null); rc=$?; set -e
    [ $rc -ne 0 ] || fail "expected failure: $*"
    [ "$(echo "$err" | wc -l)" -eq 1 ] || fail "expected one line, got: $err"
    echo "$err" | grep -q "$pat" || fail "expected '$pat' in: $err"
}
expect_err "no such file" $PY reference/export.py --ckpt "$T/missing.ckpt" --out "$T/x.safetensors"
echo "garbage" > "$T/bad.ckpt"
expect_err "not a PyTorch checkpoint" $PY reference/export.py --ckpt "$T/bad.ckpt" --out "$T/x.safetensors"
# a small-width checkpoint (same key set) keeps the malformed cases fast
$PY reference/p3d_ref/bev_export_check.py ckpt --preset r50_128x128 --config "$TINY" --any-shape --out "$T/s.ckpt"
cfg=$($PY -c "import json,sys; c=json.loads(sys.argv[1]); c['preset']='r50_128x128'; print(json.dumps(c))" "$TINY")
$PY reference/export.py --ckpt "$T/s.ckpt" --config "$cfg" --out "$T/ok.safetensors" >/dev/null
$PY - "$T" <<'PYEOF'
import sys, torch
t = sys.argv[1]
torch.save({"weights": {}}, f"{t}/nosd.ckpt")
torch.save({"state_dict": {"backbone.x": torch.zeros(1)}}, f"{t}/noprefix.ckpt")
ck = torch.load(f"{t}/s.ckpt")
del ck["state_dict"]["model.head.shared_conv.bn.running_var"]
torch.save(ck, f"{t}/missing_key.ckpt")
ck = torch.load(f"{t}/s.ckpt")
ck["state_dict"]["model.backbone.voxel_num"] = torch.tensor([64, 64, 2])
torch.save(ck, f"{t}/bad_buffer.ckpt")
PYEOF
expect_err "no 'state_dict'" $PY reference/export.py --ckpt "$T/nosd.ckpt" --out "$T/x.safetensors"
expect_err "lacks the Lightning prefix" $PY reference/export.py --ckpt "$T/noprefix.ckpt" --out "$T/x.safetensors"
expect_err "Missing key" $PY reference/export.py --ckpt "$T/missing_key.ckpt" --config "$cfg" --out "$T/x.safetensors"
expect_err "voxel_num' does not match" $PY reference/export.py --ckpt "$T/bad_buffer.ckpt" --config "$cfg" --out "$T/x.safetensors"
expect_err "size mismatch" $PY reference/export.py --ckpt "$T/s.ckpt" --out "$T/x.safetensors"  # preset widths vs small ckpt
expect_err "unknown config key" $PY reference/export.py --ckpt "$T/s.ckpt" --config '{"bogus": 1}' --out "$T/x.safetensors"
echo "bev_export_released: OK"
