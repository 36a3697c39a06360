"""Golden graphs of the DINO detector (reference/p3d_ref/dino.py).

  dino        : the whole detector on a normalised image, random weights (dino.random_init(seed)),
                with per-stage outputs: backbone{l} (C3..), src{l} (after input_proj), memory,
                enc_class_max, query_ref_unsig (selected boxes, unsigmoided; +inf at border
                proposals), dec{l}_hs (normed), dec{l}_ref (refined boxes), pred_logits, pred_boxes,
                dets ([K, 6] x0 y0 x1 y1 score label, pixels of in/orig_hw; compared as a set),
                topk_idx ([1, Q] the two-stage top-k selection, int64) and topk_scores (its
                enc_class_max values): the engine accepts this selection where it differs from
                its own only by near-ties (score gaps <= tie_tol, docs/dino.md) and runs its
                decoder in this order (pro3d/tools/golden/golden_dino.cpp).
The config is any DINO config (dino.DEFAULT_CONFIG keys); the defaults are a small model."""
import torch

from p3d_ref import dino as D
from p3d_ref.graphs import Graph

SMALL = {"num_classes": 7, "d_model": 32, "nheads": 4, "num_levels": 4, "enc_points": 2, "dec_points": 3,
         "enc_layers": 2, "dec_layers": 3, "dim_feedforward": 48, "num_queries": 40, "num_select": 30,
         "backbone_depth": 50, "backbone_width": 4,
         "return_interm_indices": [1, 2, 3], "gn_groups": 8, "pe_temperature": 20.0, "dn_labelbook_size": 7,
         "resize_short": 64, "resize_max": 420, "mean": [0.485, 0.456, 0.406], "std": [0.229, 0.224, 0.225],
         "orig_scale": 1.5}


def run_dino(cfg, shape, seed):
    cfg = dict(cfg)
    orig_scale = float(cfg.pop("orig_scale"))
    model = D.DINO(cfg).eval()
    D.random_init(model, seed)
    x = torch.randn(*shape, generator=torch.Generator().manual_seed(seed + 1))
    taps = {}
    logits, boxes = model(x, taps=taps)
    n, _, h, w = shape
    orig = torch.tensor([[round(h * orig_scale), round(w * orig_scale)]] * n, dtype=torch.int64)
    dets = D.post_process(logits, boxes, orig, model.cfg["num_select"])
    out = {k: v for k, v in taps.items() if not k.endswith("_tgt") and k != "lvl_pos"}
    out["topk_scores"] = torch.gather(taps["enc_class_max"], 1, taps["topk_idx"])
    out["pred_logits"] = logits
    out["pred_boxes"] = boxes
    out["dets"] = torch.stack(dets)
    weights = {k: v.clone() for k, v in model.state_dict().items()}
    return weights, {"image": x, "orig_hw": orig}, out


# Tolerances: fp32 through a deep random network; the engine sums in a different order than
# PyTorch (GEMM blocking), so deeper stages get looser absolute bounds. dets: a set of rows,
# box coordinates within 0.05 px, score within 1e-4, label exact.
# Measured (AVX-512 build): max-abs <= 1.1e-5 on every stage, boxes <= 1e-6, dets <= 6e-4 px.
TOL = {"atol": 1e-4, "rtol": 1e-4, "nmse": 1e-9,
       "outputs": {
           "memory": {"atol": 2e-4, "rtol": 2e-4},
           "enc_class_max": {"atol": 2e-4, "rtol": 2e-4},
           "query_ref_unsig": {"atol": 2e-4, "rtol": 2e-4},
           "pred_logits": {"atol": 2e-4, "rtol": 2e-4},
           "dets": {"mode": "rows", "rtol": 0.0, "row_atol": [0.05, 0.05, 0.05, 0.05, 1e-4, 0.0], "nmse": 1e-8},
           # exact after the near-tie alignment; tie_tol = 10x the measured engine/reference
           # difference of enc_class_max (~1e-5)
           "topk_idx": {"atol": 0.0, "rtol": 0.0, "nmse": 0.0, "tie_tol": 1e-4},
           "topk_scores": {"atol": 2e-4, "rtol": 2e-4}}}
for _l in range(16):
    TOL["outputs"][f"dec{_l}_hs"] = {"atol": 2e-4, "rtol": 2e-4}
    TOL["outputs"][f"dec{_l}_ref"] = {"atol": 2e-5, "rtol": 1e-4}
    TOL["outputs"][f"dec{_l}_boxes"] = {"atol": 2e-5, "rtol": 1e-4}
    TOL["outputs"][f"dec{_l}_logits"] = {"atol": 2e-4, "rtol": 2e-4}

GRAPHS = {
    "dino": Graph(defaults=SMALL, run=run_dino, tolerance=TOL, input_shape="1,3,64,416",
                  doc="DINO detector, per-stage taps + final detections (config: dino.DEFAULT_CONFIG keys + orig_scale)"),
}


# ViT backbone (p3d_ref/vit.py): a tiny ViT (dim 64, depth 2, 2 heads, 4x4 pretrained table, so the
# bicubic interpolation runs) + SimpleFeaturePyramid (2, 1, 0.5) + max-pool p6 -> 4 DINO levels.
VIT_SMALL = {k: v for k, v in SMALL.items()
             if k not in ("backbone_depth", "backbone_width", "return_interm_indices")}
VIT_SMALL.update({"backbone": "vit", "vit_patch": 16, "vit_dim": 64, "vit_depth": 2, "vit_heads": 2,
                  "vit_mlp_dim": 128, "vit_pretrain_grid": 4, "vit_use_cls_token": False,
                  "vit_final_norm": False, "vit_scale_factors": [2.0, 1.0, 0.5], "vit_top_block": "maxpool",
                  "vit_sfp_channels": 32})
VIT_KEYS = [k for k in VIT_SMALL if k.startswith("vit_")]


def run_vit_backbone(cfg, shape, seed):
    """The ViT + pyramid alone (weights under backbone.0.*, as in the detector's file)."""
    from p3d_ref import vit as V
    full = D.full_config(dict(cfg, backbone="vit"))
    body = V.ViTBackbone(full).eval()
    wrap = torch.nn.Sequential(body)  # names backbone.0.* below
    D.random_init(wrap, seed)
    x = torch.randn(*shape, generator=torch.Generator().manual_seed(seed + 1))
    taps = {}
    mask = torch.zeros(shape[0], shape[2], shape[3], dtype=torch.bool)
    feats = body(x, mask, taps)
    out = {"vit_pos": taps["vit_pos"], "vit_out": taps["vit_out"]}
    for l, (f, _) in enumerate(feats):
        out[f"p{l}"] = f
    weights = {"backbone." + k: v.clone() for k, v in wrap.state_dict().items()}
    return weights, {"image": x}, out


VIT_BACKBONE_DEFAULTS = {k: VIT_SMALL[k] for k in VIT_KEYS}
VIT_TOL = {"atol": 1e-4, "rtol": 1e-4, "nmse": 1e-9}

GRAPHS["dino_vit"] = Graph(defaults=VIT_SMALL, run=run_dino, tolerance=TOL, input_shape="1,3,64,416",
                           doc="DINO detector with the ViT backbone (config: dino.DEFAULT_CONFIG keys without "
                               "the ResNet ones + orig_scale; backbone must stay 'vit')")
GRAPHS["dino_vit_backbone"] = Graph(defaults=VIT_BACKBONE_DEFAULTS, run=run_vit_backbone, tolerance=VIT_TOL,
                                    input_shape="1,3,64,96",
                                    doc="ViT + SimpleFeaturePyramid alone: vit_pos (interpolated table), "
                                        "vit_out (last block, NCHW), p{l} (pyramid levels)")
