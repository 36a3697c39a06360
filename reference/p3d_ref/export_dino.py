"""DINO .pth -> engine weights file (safetensors layout; metadata graph="dino", config JSON).

The state dict (raw, or {"model": ...} as released, optional "module." prefix) is loaded into
the reference model with strict=True, so a key or shape that does not fit the config fails here
with PyTorch's message. Sizes that the state dict determines (classes, queries, d_model, layers,
FFN width, levels, backbone depth/width; with backbone.0.net.* keys the ViT backbone: backbone
"vit", vit_dim / patch / depth / mlp_dim / pretrain_grid, cls token, final norm, the pyramid's
scale factors from its simfp_{s} stage numbers, its width, and the max-pool top block when there
are more 1x1 input projections than pyramid branches) are inferred from it; --config overrides
any key (heads and points cannot be told apart from the shapes: defaults 8 / 4, vit_heads 6).
Written tensors: the model's state dict with the duplicated shared heads removed
(transformer.decoder.{bbox,class}_embed.* and {bbox,class}_embed.{1..}: the engine reads index 0).
label_enc.weight (DN only) is kept, so the file is a faithful copy; the engine skips it."""
import json
import re

import torch

from p3d_ref import dino as D
from p3d_ref import st


def infer_vit(sd, cfg):
    """ViT backbone sizes from the shapes (heads cannot be told apart: default 6 / --config)."""
    n = "backbone.0.net."
    D, _, p, _ = map(int, sd[n + "patch_embed.proj.weight"].shape)
    cfg.update({"backbone": "vit", "vit_dim": D, "vit_patch": p})
    if n + "pos_embed" in sd:
        cfg["vit_pretrain_grid"] = int(round((int(sd[n + "pos_embed"].shape[1]) - 1) ** 0.5))
    cfg["vit_use_cls_token"] = n + "cls_token" in sd
    cfg["vit_final_norm"] = n + "norm.weight" in sd
    blocks = {int(m.group(1)) for k in sd for m in [re.match(r"backbone\.0\.net\.blocks\.(\d+)\.", k)] if m}
    cfg["vit_depth"] = max(blocks) + 1 if blocks else 0
    if n + "blocks.0.mlp.fc1.weight" in sd:
        cfg["vit_mlp_dim"] = int(sd[n + "blocks.0.mlp.fc1.weight"].shape[0])
    stages = sorted({int(m.group(1)) for k in sd for m in [re.match(r"backbone\.0\.simfp_(\d+)\.", k)] if m})
    cfg["vit_scale_factors"] = [float(p) / 2 ** s for s in stages]
    c1 = [k for k in sd if re.match(r"backbone\.0\.simfp_\d+\.\d+\.norm\.weight$", k)]
    if c1:
        cfg["vit_sfp_channels"] = int(sd[c1[0]].shape[0])
    n_proj1 = 0
    while f"input_proj.{n_proj1}.0.weight" in sd and sd[f"input_proj.{n_proj1}.0.weight"].shape[-1] == 1:
        n_proj1 += 1
    cfg["vit_top_block"] = "maxpool" if n_proj1 > len(stages) else "none"


def infer_config(sd):
    cfg = {}
    if "backbone.0.net.patch_embed.proj.weight" in sd:
        infer_vit(sd, cfg)
    def has(k):
        return k in sd
    if has("class_embed.0.weight"):
        cfg["num_classes"], cfg["d_model"] = map(int, sd["class_embed.0.weight"].shape)
    if has("transformer.tgt_embed.weight"):
        cfg["num_queries"] = int(sd["transformer.tgt_embed.weight"].shape[0])
    if has("transformer.level_embed"):
        cfg["num_levels"] = int(sd["transformer.level_embed"].shape[0])
    enc = {int(m.group(1)) for k in sd for m in [re.match(r"transformer\.encoder\.layers\.(\d+)\.", k)] if m}
    dec = {int(m.group(1)) for k in sd for m in [re.match(r"transformer\.decoder\.layers\.(\d+)\.", k)] if m}
    if enc:
        cfg["enc_layers"] = max(enc) + 1
    if dec:
        cfg["dec_layers"] = max(dec) + 1
    if has("transformer.encoder.layers.0.linear1.weight"):
        cfg["dim_feedforward"] = int(sd["transformer.encoder.layers.0.linear1.weight"].shape[0])
    if has("label_enc.weight"):
        cfg["dn_labelbook_size"] = int(sd["label_enc.weight"].shape[0]) - 1
    if has("backbone.0.body.conv1.weight"):
        cfg["backbone_width"] = int(sd["backbone.0.body.conv1.weight"].shape[0])
    if cfg.get("backbone") == "vit":
        return cfg
    layers = []
    for i in range(1, 5):
        blocks = {int(m.group(1)) for k in sd for m in [re.match(rf"backbone\.0\.body\.layer{i}\.(\d+)\.", k)] if m}
        layers.append(max(blocks) + 1 if blocks else 0)
    bottleneck = "backbone.0.body.layer1.0.conv3.weight" in sd
    for depth, (blk, n) in D.ResNetBody.DEPTHS.items():
        if n == layers and (blk.expansion == 4) == bottleneck:
            cfg["backbone_depth"] = depth
    # which backbone stages feed input_proj: match input channels of input_proj.{l}.0 (1x1 convs)
    if "backbone_depth" in cfg and "backbone_width" in cfg:
        exp = 4 if bottleneck else 1
        stage_ch = [cfg["backbone_width"] * 2 ** i * exp for i in range(4)]
        idx = []
        l = 0
        while f"input_proj.{l}.0.weight" in sd and sd[f"input_proj.{l}.0.weight"].shape[-1] == 1:
            c = int(sd[f"input_proj.{l}.0.weight"].shape[1])
            if c not in stage_ch:
                break
            idx.append(stage_ch.index(c))
            l += 1
        if idx:
            cfg["return_interm_indices"] = idx
    return cfg


def export(pth, overrides, out, dtype="F32"):
    try:
        sd = D.load_state_dict_file(pth)
    except Exception as e:  # noqa: BLE001 - one clear line for any unreadable file
        raise SystemExit(f"export: {pth}: cannot read a DINO state dict ({e})")
    cfg = infer_config(sd)
    cfg.update(overrides)
    if "class_names" not in cfg and cfg.get("num_classes", 91) == 91:
        cfg["class_names"] = D.COCO91
    try:
        model = D.DINO(cfg)
    except (ValueError, KeyError) as e:
        raise SystemExit(f"export: {pth}: bad config: {e}")
    try:
        model.load_state_dict(sd, strict=True)
    except RuntimeError as e:
        raise SystemExit(f"export: {pth}: state dict does not fit the DINO config {json.dumps(cfg)}:\n{e}")
    full = model.state_dict()
    keep = {}
    for k, v in full.items():
        if k.startswith("transformer.decoder.bbox_embed.") or k.startswith("transformer.decoder.class_embed."):
            continue
        m = re.match(r"(bbox_embed|class_embed)\.(\d+)\.", k)
        if m and m.group(2) != "0":
            continue
        keep[k] = v.float().contiguous()
    st.save(out, st.to_storage(keep, dtype), {"graph": "dino", "config": json.dumps(model.cfg, sort_keys=True)})
    return out
