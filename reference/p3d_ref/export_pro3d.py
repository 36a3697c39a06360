"""Pro3D checkpoint -> the engine's weights file (called by reference/export.py --pro3d).

Accepts a PyTorch-Lightning checkpoint (a dict with "state_dict"; a common "model." prefix is
stripped) or a plain state dict, with the module paths of docs/pro3d.md. The state dict is loaded
into p3d_ref.pro3d_model.Pro3D with strict=True, the four LSSFPN buffers are checked against the
config, and every entry is written under its name (metadata graph = "pro3d", config = the full
flat Pro3DConfig as JSON), the same names the pro3d goldens carry.

Config: --config JSON merged over a preset (default pro3d_r101). Keys the state dict fixes and
--config does not give are read from it: use_prior (stem input channels), prompt_pe (Gaussian
matrix width vs d), class_token (class_embed present), fusion_mlp, bev_encoder and bev_conv_out."""
import json

import torch

from p3d_ref import export_bev
from p3d_ref import pro3d_model as pm
from p3d_ref import st

fail = export_bev.fail


def read_state_dict(path):
    ck = export_bev.load_torch(path)
    sd = ck.get("state_dict", ck) if isinstance(ck, dict) else None
    if not isinstance(sd, dict) or not sd or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        fail(f"{path}: neither a Lightning checkpoint nor a state dict of tensors")
    if all(k.startswith(export_bev.PREFIX) for k in sd):
        sd = {k[len(export_bev.PREFIX):]: v for k, v in sd.items()}
    return sd


def inferred_keys(sd, path):
    """Structural config keys that the state dict fixes."""
    need = ["backbone.img_backbone.conv1.weight", "prompt_encoder.pe_gaussian", "fusion.mlp.lin1.weight",
            "prompt_encoder.corner_embed.weight"]
    for k in need:
        if k not in sd:
            fail(f"{path}: state dict has no '{k}' (not a Pro3D checkpoint)")
    d = sd["prompt_encoder.corner_embed.weight"].shape[1]
    out = {"use_prior": sd["backbone.img_backbone.conv1.weight"].shape[1] == 6,
           "prompt_pe": "fourier" if sd["prompt_encoder.pe_gaussian"].shape[1] * 2 == d else "linear",
           "class_token": "embed" if "prompt_encoder.class_embed.weight" in sd else "id",
           "fusion_mlp": int(sd["fusion.mlp.lin1.weight"].shape[0]),
           "bev_encoder": "single_conv" if "head.bev_encoder.conv.weight" in sd else "resnet_fpn"}
    if out["bev_encoder"] == "single_conv":
        out["bev_conv_out"] = int(sd["head.bev_encoder.conv.weight"].shape[0])
    return out


def build(ckpt_path, cfg):
    sd = read_state_dict(ckpt_path)
    cfg = dict(inferred_keys(sd, ckpt_path), **cfg)
    try:
        full = pm.make_config(cfg)
    except ValueError as e:
        fail(f"--config: {e}")
    model = pm.Pro3D(full).eval()
    want_buffers = {k: model.state_dict()[k].clone() for k in export_bev.BUFFERS}
    try:
        model.load_state_dict(sd, strict=True)
    except RuntimeError as e:
        first = [ln.strip() for ln in str(e).splitlines() if ln.strip()][:3]
        fail(f"{ckpt_path}: state_dict does not match the Pro3D config: {' '.join(first)}")
    export_bev.check_buffers(want_buffers, sd, ckpt_path)
    return model, full


def export(ckpt_path, cfg, out, meta=None, dtype="F32"):
    """meta: extra metadata entries (str -> str), e.g. preprocess. dtype: float storage (F32 | F16)."""
    model, full = build(ckpt_path, cfg)
    st.save(out, st.to_storage(dict(model.state_dict()), dtype, export_bev.BUFFERS), {"graph": "pro3d", "config": json.dumps(full, sort_keys=True), **(meta or {})})
    return out
