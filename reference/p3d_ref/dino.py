"""DINO (DETR with Improved deNoising anchOr boxes), 4-scale, inference, in plain PyTorch.

Module and parameter names equal IDEA-Research/DINO's (commit faa8520), so a released checkpoint
loads with strict=True:
  backbone.0.body.*            torchvision ResNet (FrozenBN buffers), config backbone "resnet"
  backbone.0.net.*, backbone.0.simfp_{s}.*   ViT + SimpleFeaturePyramid (p3d_ref/vit.py), backbone "vit"
  input_proj.{l}.0 / .1        Conv2d + GroupNorm
  transformer.*                encoder, decoder (+ decoder.bbox_embed / class_embed duplicates),
                               level_embed, tgt_embed, enc_output(_norm), enc_out_{class,bbox}_embed
  class_embed.{i}, bbox_embed.{i}   one shared Linear / MLP repeated per decoder layer
  label_enc.weight             DN-only (training); loaded, never used at inference
All sizes come from the config (see DEFAULT_CONFIG). forward() also fills a dict of stage taps."""
import copy

import cv2
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from p3d_ref.dino_backbone import Backbone, Joiner, PositionEmbeddingSineHW, ResNetBody  # noqa: F401
from p3d_ref.dino_transformer import MLP, DeformableTransformer, inverse_sigmoid
from p3d_ref.vit import ViTBackbone, check_vit_config

COCO91 = ["N/A", "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
          "traffic light", "fire hydrant", "N/A", "stop sign", "parking meter", "bench", "bird", "cat", "dog",
          "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "N/A", "backpack", "umbrella", "N/A",
          "N/A", "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "sports ball", "kite",
          "baseball bat", "baseball glove", "skateboard", "surfboard", "tennis racket", "bottle", "N/A",
          "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple", "sandwich", "orange",
          "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch", "potted plant", "bed",
          "N/A", "dining table", "N/A", "N/A", "toilet", "N/A", "tv", "laptop", "mouse", "remote", "keyboard",
          "cell phone", "microwave", "oven", "toaster", "sink", "refrigerator", "N/A", "book", "clock", "vase",
          "scissors", "teddy bear", "hair drier", "toothbrush"]

# DINO_4scale.py defaults (R50). class_names: optional, len == num_classes when given.
DEFAULT_CONFIG = {
    "num_classes": 91, "d_model": 256, "nheads": 8, "num_levels": 4, "enc_points": 4, "dec_points": 4,
    "enc_layers": 6, "dec_layers": 6, "dim_feedforward": 2048, "num_queries": 900, "num_select": 300,
    "backbone_depth": 50, "backbone_width": 64,
    "return_interm_indices": [1, 2, 3], "gn_groups": 32, "pe_temperature": 20.0, "dn_labelbook_size": 91,
    "resize_short": 800, "resize_max": 1333,
    "mean": [0.485, 0.456, 0.406], "std": [0.229, 0.224, 0.225],
    "resize": "pil_bilinear",  # or "cv_linear" (cv2.resize INTER_LINEAR); see preprocess()
    # "resnet" (backbone_depth / backbone_width / return_interm_indices) or "vit" (the vit_* keys:
    # p3d_ref/vit.py; defaults = ViT-S/16 + SimpleFeaturePyramid (2, 1, 0.5) + max-pool p6)
    "backbone": "resnet",
    "vit_patch": 16, "vit_dim": 384, "vit_depth": 12, "vit_heads": 6, "vit_mlp_dim": 1536,
    "vit_pretrain_grid": 14, "vit_use_cls_token": False, "vit_final_norm": False,
    "vit_scale_factors": [2.0, 1.0, 0.5], "vit_top_block": "maxpool", "vit_sfp_channels": 256,
}


def full_config(cfg):
    c = dict(DEFAULT_CONFIG)
    c.update(cfg)
    unknown = set(c) - set(DEFAULT_CONFIG) - {"class_names"}
    if unknown:
        raise ValueError(f"unknown DINO config keys {sorted(unknown)}")
    if c["d_model"] % c["nheads"] or c["d_model"] % 2 or c["d_model"] % c["gn_groups"]:
        raise ValueError("d_model must be even and divisible by nheads and gn_groups")
    if c["resize"] not in ("pil_bilinear", "cv_linear"):
        raise ValueError("resize must be 'pil_bilinear' or 'cv_linear'")
    if c["backbone"] not in ("resnet", "vit"):
        raise ValueError("backbone must be 'resnet' or 'vit'")
    if c["backbone"] == "vit":
        check_vit_config(c)
        n_back = len(c["vit_scale_factors"]) + (1 if c["vit_top_block"] == "maxpool" else 0)
        if c["num_levels"] < n_back:
            raise ValueError("num_levels must be >= the number of pyramid levels")
    elif c["num_levels"] < len(c["return_interm_indices"]):
        raise ValueError("num_levels must be >= len(return_interm_indices)")
    return c


class DINO(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        cfg = full_config(cfg)
        self.cfg = cfg
        d, L = cfg["d_model"], cfg["num_levels"]
        self.num_feature_levels = L
        body = ViTBackbone(cfg) if cfg["backbone"] == "vit" else Backbone(cfg)
        self.backbone = Joiner(body, PositionEmbeddingSineHW(d // 2, cfg["pe_temperature"]))
        self.transformer = DeformableTransformer(cfg)
        chans = self.backbone.num_channels
        g = cfg["gn_groups"]
        projs = [nn.Sequential(nn.Conv2d(c, d, 1), nn.GroupNorm(g, d)) for c in chans]
        cin = chans[-1]
        for _ in range(L - len(chans)):
            projs.append(nn.Sequential(nn.Conv2d(cin, d, 3, 2, 1), nn.GroupNorm(g, d)))
            cin = d
        self.input_proj = nn.ModuleList(projs)
        self.label_enc = nn.Embedding(cfg["dn_labelbook_size"] + 1, d)  # DN only
        _class_embed = nn.Linear(d, cfg["num_classes"])
        _bbox_embed = MLP(d, d, 4, 3)
        nl = cfg["dec_layers"]
        self.bbox_embed = nn.ModuleList([_bbox_embed for _ in range(nl)])
        self.class_embed = nn.ModuleList([_class_embed for _ in range(nl)])
        self.transformer.decoder.bbox_embed = self.bbox_embed
        self.transformer.decoder.class_embed = self.class_embed
        self.transformer.enc_out_bbox_embed = copy.deepcopy(_bbox_embed)
        self.transformer.enc_out_class_embed = copy.deepcopy(_class_embed)

    def forward(self, x, mask=None, taps=None):
        """x (bs, 3, H, W) normalised; mask (bs, H, W) bool True = padding (None: no padding).
        Returns pred_logits (bs, Q, C), pred_boxes (bs, Q, 4) cxcywh in [0, 1] of the input."""
        if mask is None:
            mask = torch.zeros(x.shape[0], x.shape[2], x.shape[3], dtype=torch.bool)
        feats, poss = self.backbone(x, mask)
        srcs, masks = [], []
        for l, (f, m) in enumerate(feats):
            if taps is not None:
                taps[f"backbone{l}"] = f
            srcs.append(self.input_proj[l](f))
            masks.append(m)
        for l in range(len(srcs), self.num_feature_levels):
            src = self.input_proj[l](feats[-1][0] if l == len(feats) else srcs[-1])
            m = F.interpolate(mask[None].float(), size=src.shape[-2:]).to(torch.bool)[0]
            srcs.append(src)
            masks.append(m)
            poss.append(self.backbone[1](m).to(src.dtype))
        if taps is not None:
            for l, s in enumerate(srcs):
                taps[f"src{l}"] = s
        hs, reference = self.transformer(srcs, masks, poss, taps)
        hs[0] = hs[0] + self.label_enc.weight[0, 0] * 0.0
        boxes, logits = [], []
        for lid, (ref_sig, bbox_embed, layer_hs) in enumerate(zip(reference[:-1], self.bbox_embed, hs)):
            boxes.append((bbox_embed(layer_hs) + inverse_sigmoid(ref_sig)).sigmoid())
            logits.append(self.class_embed[lid](layer_hs))
        if taps is not None:
            for lid in range(len(hs)):
                taps[f"dec{lid}_hs"] = hs[lid]
                taps[f"dec{lid}_ref"] = reference[lid + 1]
                taps[f"dec{lid}_boxes"] = boxes[lid]
                taps[f"dec{lid}_logits"] = logits[lid]
        return logits[-1], boxes[-1]


def post_process(pred_logits, pred_boxes, target_sizes, num_select):
    """DINO PostProcess (no NMS): top-k over queries x classes of sigmoid(logits).
    target_sizes (bs, 2) = (h, w) of the original image. Returns per image a (K, 6) tensor
    [x0, y0, x1, y1, score, label] with boxes in original pixels."""
    prob = pred_logits.sigmoid()
    bs, Q, C = prob.shape
    topk_values, topk_indexes = torch.topk(prob.view(bs, -1), num_select, dim=1)
    topk_boxes = topk_indexes // C
    labels = topk_indexes % C
    cx, cy, w, h = pred_boxes.unbind(-1)
    xyxy = torch.stack([cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h], -1)
    xyxy = torch.gather(xyxy, 1, topk_boxes.unsqueeze(-1).repeat(1, 1, 4))
    img_h, img_w = target_sizes.unbind(1)
    scale = torch.stack([img_w, img_h, img_w, img_h], 1).to(xyxy.dtype)
    xyxy = xyxy * scale[:, None, :]
    return [torch.cat([xyxy[i], topk_values[i, :, None], labels[i, :, None].to(xyxy.dtype)], 1) for i in range(bs)]


def resize_hw(h, w, short, max_size):
    """DINO's get_size_with_aspect_ratio: (oh, ow) for shorter side `short`, longer side <= max_size."""
    size = short
    if max_size is not None and max_size > 0:
        mn, mx = float(min(w, h)), float(max(w, h))
        if mx / mn * size > max_size:
            size = int(round(max_size * mn / mx))
    if (w <= h and w == size) or (h <= w and h == size):
        return h, w
    if w < h:
        return int(size * h / w), size
    return size, int(size * w / h)


def preprocess(img_bgr, cfg):
    """The engine's preprocessing (pro3d/models/dino/preprocess.cpp): BGR uint8 -> RGB, resize to
    resize_hw with cfg["resize"]: "pil_bilinear" (default) = PIL Image.resize(BILINEAR), what
    DINO's transforms do (torchvision F.resize on a PIL image), or "cv_linear" = cv2.resize
    INTER_LINEAR; then (x/255 - mean)/std in float32. Returns (1, 3, oh, ow) tensor."""
    cfg = full_config(cfg)
    h, w = img_bgr.shape[:2]
    oh, ow = resize_hw(h, w, cfg["resize_short"], cfg["resize_max"])
    rgb = cv2.cvtColor(img_bgr, cv2.COLOR_BGR2RGB)
    if (oh, ow) != (h, w):
        if cfg["resize"] == "cv_linear":
            rgb = cv2.resize(rgb, (ow, oh), interpolation=cv2.INTER_LINEAR)
        else:
            from PIL import Image
            rgb = np.asarray(Image.fromarray(rgb).resize((ow, oh), Image.BILINEAR))
    x = rgb.astype(np.float32) / np.float32(255.0)
    x = (x - np.array(cfg["mean"], np.float32)) / np.array(cfg["std"], np.float32)
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None]


def random_init(model, seed, scale=1.0):
    """Deterministic random weights with realistic magnitudes (tests/bench): fan-in scaled normals,
    offsets spread over a few pixels, FrozenBN stats near identity, random GroupNorm/LN affine."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in list(model.named_parameters()) + list(model.named_buffers()):
            if name.endswith("running_var"):
                p.copy_(torch.rand(p.shape, generator=g) * 0.5 + 0.75)
            elif name.endswith("running_mean"):
                p.copy_(torch.randn(p.shape, generator=g) * 0.1)
            elif p.dim() == 1:
                if ".bn" in name or "downsample.1" in name or "norm" in name or name.endswith(".1.weight"):
                    base = 1.0 if name.endswith("weight") else 0.0
                    p.copy_(base + torch.randn(p.shape, generator=g) * 0.1)
                else:
                    p.copy_(torch.randn(p.shape, generator=g) * 0.1 * scale)
            else:
                fan_in = p[0].numel() if p.dim() > 1 else 1
                std = scale / max(fan_in, 1) ** 0.5
                if "sampling_offsets" in name:
                    std *= 2.0
                if "tgt_embed" in name or "level_embed" in name or "label_enc" in name:
                    std = 1.0
                if name.endswith("pos_embed") or name.endswith("cls_token"):
                    std = 0.5
                p.copy_(torch.randn(p.shape, generator=g) * std)
        # offsets: a few pixels of spread, as in trained models
        for name, p in model.named_parameters():
            if name.endswith("sampling_offsets.bias"):
                p.copy_(torch.randn(p.shape, generator=g) * 2.0)
    return model


def load_state_dict_file(path):
    """A DINO .pth: a raw state dict or {"model": state_dict} (as released)."""
    sd = torch.load(path, map_location="cpu")
    if isinstance(sd, dict) and "model" in sd and isinstance(sd["model"], dict):
        sd = sd["model"]
    if not isinstance(sd, dict):
        raise ValueError(f"{path}: not a state dict")
    # DDP-trained checkpoints may prefix "module."
    if sd and all(k.startswith("module.") for k in sd):
        sd = {k[len("module."):]: v for k, v in sd.items()}
    return sd
