"""BEVHeight Lightning checkpoint -> the engine's weights file (called by reference/export.py --ckpt).

The checkpoint's state_dict (keys "model.<name>") is loaded into the plain-PyTorch reference
(p3d_ref.bev_model.BEVHeight) with strict=True, the four LSSFPN buffers are checked against the
config, and every state-dict entry is written under its name without the "model." prefix
(safetensors layout; metadata graph = "bevheight", config = the full flat config as JSON).

Config: --config JSON merged over a preset. Without a "preset" key the preset is inferred from
the checkpoint (ResNet-101 -> r101_256x256, ResNet-50 -> r50_128x128)."""
import json
import re

import torch

from p3d_ref import bev_model as bm
from p3d_ref import st

PREFIX = "model."


def fail(msg):
    raise SystemExit(f"export: {msg}")


def load_torch(path):
    """torch.load on the CPU; a missing or unreadable file is one export: line."""
    try:
        return torch.load(path, map_location="cpu")
    except FileNotFoundError:
        fail(f"{path}: no such file")
    except Exception as e:  # noqa: BLE001 - torch raises many types for a bad file
        fail(f"{path}: not a PyTorch checkpoint ({type(e).__name__}: {e})")


def read_checkpoint(path):
    ck = load_torch(path)
    if not isinstance(ck, dict) or "state_dict" not in ck or not isinstance(ck["state_dict"], dict):
        fail(f"{path}: no 'state_dict' (expected a PyTorch-Lightning checkpoint)")
    sd = ck["state_dict"]
    bad = [k for k in sd if not k.startswith(PREFIX)]
    if bad:
        fail(f"{path}: state_dict key '{bad[0]}' lacks the Lightning prefix '{PREFIX}' ({len(bad)} such keys)")
    return {k[len(PREFIX):]: v for k, v in sd.items()}


def infer_preset(sd):
    blocks = {int(m.group(1)) for k in sd for m in [re.match(r"backbone\.img_backbone\.layer3\.(\d+)\.", k)] if m}
    n = max(blocks) + 1 if blocks else 0
    return {23: "r101_256x256", 6: "r50_128x128"}.get(n)


BUFFERS = ["backbone.voxel_size", "backbone.voxel_coord", "backbone.voxel_num", "backbone.frustum"]


def check_buffers(want_buffers, sd, path):
    """The checkpoint's buffers must equal those the config builds (load_state_dict copies them
    without comparing values)."""
    for name in BUFFERS:
        want = want_buffers[name]
        got = sd[name]
        if got.dtype != want.dtype:
            fail(f"{path}: buffer '{name}' has dtype {got.dtype}, expected {want.dtype}")
        if not torch.allclose(got.double(), want.double(), rtol=1e-6, atol=1e-6):
            fail(f"{path}: buffer '{name}' does not match the config (checkpoint {got.flatten()[:6].tolist()}..., "
                 f"config {want.flatten()[:6].tolist()}...): pass the training config with --config")


def build(ckpt_path, cfg):
    sd = read_checkpoint(ckpt_path)
    cfg = dict(cfg)
    if "preset" not in cfg:
        p = infer_preset(sd)
        if p is None:
            fail(f"{ckpt_path}: cannot infer the ResNet depth; give --config '{{\"preset\": ...}}'")
        cfg["preset"] = p
    try:
        full = bm.make_config(cfg)
    except ValueError as e:
        fail(f"--config: {e}")
    model = bm.BEVHeight(full).eval()
    want_buffers = {k: model.state_dict()[k].clone() for k in BUFFERS}
    try:
        model.load_state_dict(sd, strict=True)
    except RuntimeError as e:
        first = [ln.strip() for ln in str(e).splitlines() if ln.strip()][:3]
        fail(f"{ckpt_path}: state_dict does not match the BEVHeight config: {' '.join(first)}")
    check_buffers(want_buffers, sd, ckpt_path)
    return model, full


def export(ckpt_path, cfg, out, meta=None, dtype="F32"):
    """meta: extra metadata entries (str -> str), e.g. preprocess. dtype: float storage (F32 | F16)."""
    model, full = build(ckpt_path, cfg)
    tensors = st.to_storage(dict(model.state_dict()), dtype, BUFFERS)
    st.save(out, tensors, {"graph": "bevheight", "config": json.dumps(full, sort_keys=True), **(meta or {})})
    return out
