"""Model side of reference/train.py: the training configs (full and tiny, training.md §7.2), the
initialisation rules of training.md §1.5, the frozen stem, and the batched Pro3D training forward
(the reference's Pro3D.forward runs one frame; HeightNet's BatchNorm1d needs B >= 2 in train mode)."""
import copy
import math

import torch
import torch.nn as nn

from p3d_ref import bev_model as bm
from p3d_ref import pro3d_model as pm

# Tiny BEVHeight (training.md §7.2, with a ResNet-18 image trunk as the brief asks): 288x512 input,
# 64x64 BEV grid of 1.6 m cells over the DAIR range, D = 30 bins.
BEV_TINY = dict(copy.deepcopy(bm.R101_256), img_depth=18, img_base_width=32, img_neck_out=32,
                final_h=288, final_w=512, x_bound=[0.0, 102.4, 1.6], y_bound=[-51.2, 51.2, 1.6],
                d_bound=[-2.0, 0.0, 30], height_mid=64, context_channels=32, bev_base=32, bev_neck_out=16,
                share_conv=32, head_conv=32, coder_voxel_size=[0.4, 0.4])
# The same knobs under Pro3D's keys (single-conv BEV encoder, functionality tasks).
PRO3D_TINY = dict(copy.deepcopy(pm.PRO3D_R101), img_depth=18, img_base_width=32, img_neck_out=32,
                  final_h=288, final_w=512, x_bound=[0.0, 102.4, 1.6], y_bound=[-51.2, 51.2, 1.6],
                  d_bound=[-2.0, 0.0, 30], height_mid=64, context_channels=32, share_conv=32, head_conv=32,
                  coder_voxel_size=[0.4, 0.4], fusion_heads=4, fusion_mlp=256, bev_conv_out=32)
# A still smaller pair for the tests (2-core CI): 128x256 input, 32x32 BEV grid of 3.2 m.
SMOKE = dict(img_base_width=16, img_neck_out=16, final_h=128, final_w=256, x_bound=[0.0, 102.4, 3.2],
             y_bound=[-51.2, 51.2, 3.2], d_bound=[-2.0, 0.0, 16], height_mid=32, context_channels=16,
             share_conv=16, head_conv=16, coder_voxel_size=[0.8, 0.8])
BEV_SMOKE = dict(copy.deepcopy(BEV_TINY), bev_base=16, bev_neck_out=8, **SMOKE)
PRO3D_SMOKE = dict(copy.deepcopy(PRO3D_TINY), fusion_heads=2, fusion_mlp=64, bev_conv_out=16, **SMOKE)

CONFIGS = {"bev_full": ("bev", bm.R101_256), "bev_tiny": ("bev", BEV_TINY), "bev_smoke": ("bev", BEV_SMOKE),
           "pro3d_full": ("pro3d", pm.PRO3D_R101), "pro3d_tiny": ("pro3d", PRO3D_TINY),
           "pro3d_smoke": ("pro3d", PRO3D_SMOKE)}
GROUPINGS = {"function": (pm.FUNCTION_TASKS, pm.FUNCTION_GROUPS, [4, 0.85, 0.175]),
             "appearance": (pm.APPEARANCE_TASKS, pm.APPEARANCE_GROUPS, [4, 10, 0.85, 0.175])}
# BEVHeight's head tasks (no class groups: the head classes are BEVHeight's 10). appearance = the
# released 6 tasks (the configs' own); function = the same 10 classes in the same flattened
# order, grouped as Pro3D's vehicle / cyclist / pedestrian tasks, with Pro3D's radii.
BEV_GROUPINGS = {"function": ([["car", "truck", "construction_vehicle", "bus", "trailer", "barrier"],
                               ["motorcycle", "bicycle"], ["pedestrian", "traffic_cone"]], [4, 0.85, 0.175]),
                 "appearance": (bm.R101_256["tasks"], bm.R101_256["min_radius"])}
DEFAULT_GROUPING = {"pro3d": "function", "bev": "appearance"}


def make_config(name, overrides, grouping=None):
    """-> (kind, full model config). grouping: the head tasks (None: the kind's default,
    DEFAULT_GROUPING); overrides: JSON keys merged last."""
    kind, base = CONFIGS[name]
    cfg = copy.deepcopy(base)
    grouping = grouping or DEFAULT_GROUPING[kind]
    if kind == "pro3d":
        tasks, groups, radii = GROUPINGS[grouping]
        cfg.update(tasks=copy.deepcopy(tasks), class_groups=copy.deepcopy(groups), min_radius=list(radii))
    else:
        tasks, radii = BEV_GROUPINGS[grouping]
        cfg.update(tasks=copy.deepcopy(tasks), min_radius=list(radii))
    cfg.update(copy.deepcopy(overrides))
    unknown = set(cfg) - set(base)
    if unknown:
        raise ValueError(f"unknown config key(s) {sorted(unknown)}")
    if kind == "pro3d":
        pm.check_config(cfg)
    check_grid(cfg)
    return kind, cfg


def check_grid(cfg):
    """training.md §7.2 rules: BEV size divisible by 8, final_dim by 32 (C5 of the image ResNet must be an integer map)."""
    nx = round((cfg["x_bound"][1] - cfg["x_bound"][0]) / cfg["x_bound"][2])
    ny = round((cfg["y_bound"][1] - cfg["y_bound"][0]) / cfg["y_bound"][2])
    if nx % 8 or ny % 8:
        raise ValueError(f"BEV grid {nx}x{ny} must be divisible by 8")
    if cfg["final_h"] % 32 or cfg["final_w"] % 32:
        raise ValueError(f"final_dim {cfg['final_h']}x{cfg['final_w']} must be divisible by 32 (the image neck upsamples C5)")
    osf = cfg["out_size_factor"]
    if abs(cfg["coder_voxel_size"][0] * osf - cfg["x_bound"][2]) > 1e-6:
        raise ValueError("coder_voxel_size * out_size_factor must equal the x_bound step")


def head_names(kind, cfg):
    return [c for t in cfg["tasks"] for c in t]


def class_map(kind, cfg):
    """DAIR type -> head class name."""
    from p3d_ref.train_data import BEV_CLASS_MAP
    if kind == "bev":
        return dict(BEV_CLASS_MAP)
    out = {}
    for g, members in cfg["class_groups"].items():
        for c in members:
            out[c] = g
    return out


def kitti_map(kind, cfg):
    """Head class -> KITTI type for validation labels (bev_geom.DAIR_MAP plus Pro3D's groups)."""
    from p3d_ref import bev_geom
    m = dict(bev_geom.DAIR_MAP)
    m.update(vehicle="Car", cyclist="Cyclist", tricyclist="Cyclist", motorcyclist="Cyclist", barrowlist="Cyclist")
    return m


def build(kind, cfg):
    model = bm.BEVHeight(cfg) if kind == "bev" else pm.Pro3D(cfg)
    init_weights_(model)
    return model


def _kaiming_fan_out(m):
    nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
    if m.bias is not None:
        nn.init.zeros_(m.bias)


def init_weights_(model):
    """training.md §1.5: ConvModules Kaiming fan_out + BN 1/0; BEV trunk Kaiming fan_out with
    zero-init residual norm2; SECONDFPN ConvTranspose2d Kaiming; ASPP convs Kaiming fan_in;
    DCN conv_offset zero; the rest PyTorch's default. No heatmap bias (parity)."""
    for m in model.modules():
        if isinstance(m, bm.ConvModule):
            _kaiming_fan_out(m.conv)
            nn.init.ones_(m.bn.weight)
            nn.init.zeros_(m.bn.bias)
        elif isinstance(m, bm.SECONDFPN):
            for d in m.deblocks:
                if isinstance(d[0], nn.ConvTranspose2d):
                    _kaiming_fan_out(d[0])
        elif isinstance(m, bm.ASPP):
            for c in m.modules():
                if isinstance(c, nn.Conv2d):
                    nn.init.kaiming_normal_(c.weight)
                elif isinstance(c, nn.BatchNorm2d):
                    nn.init.ones_(c.weight)
                    nn.init.zeros_(c.bias)
        elif isinstance(m, bm.DCN):
            nn.init.zeros_(m.conv_offset.weight)
            nn.init.zeros_(m.conv_offset.bias)
    trunk = getattr(model.head, "trunk", None)
    if trunk is not None:
        for c in trunk.modules():
            if isinstance(c, nn.Conv2d):
                _kaiming_fan_out(c)
            elif isinstance(c, nn.BatchNorm2d):
                nn.init.ones_(c.weight)
                nn.init.zeros_(c.bias)
        for c in trunk.modules():
            if isinstance(c, bm.BasicBlock):
                nn.init.zeros_(c.bn2.weight)


def set_heatmap_bias_(model, value):
    for t in model.head.task_heads:
        nn.init.constant_(t.heatmap[-1].bias, value)


def freeze_stem_(model):
    """frozen_stages = 0: conv1 + bn1 of the image backbone keep their weights; bn1 stays in eval."""
    bb = model.backbone.img_backbone
    for p in list(bb.conv1.parameters()) + list(bb.bn1.parameters()):
        p.requires_grad_(False)


def train_mode_(model, frozen_stem):
    model.train()
    if frozen_stem:
        model.backbone.img_backbone.bn1.eval()


def forward_train(model, kind, batch):
    """-> list over tasks of prediction dicts (B_eff samples)."""
    if kind == "bev":
        img, prior = split_prior(model.cfg, batch["img"])
        return model(img, batch["mats"], prior=prior)
    bb = model.backbone
    feats = bb.img_backbone(batch["img"])
    neck = bb.img_neck(feats)
    pe = model.prompt_encoder.dense_pe(neck.shape[2], neck.shape[3])
    toks = [model.prompt_encoder(b, c) for b, c in zip(batch["prompts"], batch["prompt_classes"])]
    T = max(t.shape[0] for t in toks)
    d = neck.shape[1]
    tokens = torch.zeros(len(toks), T, d)
    mask = torch.ones(len(toks), T, dtype=torch.bool)
    for i, t in enumerate(toks):
        tokens[i, :t.shape[0]] = t
        mask[i, :t.shape[0]] = False
    fused = model.fusion(neck, pe, tokens, mask if T and bool(mask.any()) else None)
    out = bb.height_net(fused, bm.camera_vector(batch["mats"]))
    logits, context = out[:, :bb.D], out[:, bb.D:bb.D + bb.C]
    _, bev = bb.lift_pool(logits, context, batch["mats"])
    return model.head(bev)


def split_prior(cfg, img):
    """A batch's img [B, 3 | 6, H, W] -> (frame, scene prior or None): the data set stacks the
    prior's channels after the frame's when the model has use_prior."""
    if cfg.get("use_prior", False):
        return img[:, :3], img[:, 3:]
    return img, None


def param_count(model):
    return sum(p.numel() for p in model.parameters())


def lr_at(base, epoch, milestones, gamma=0.1):
    return base * gamma ** sum(epoch >= m for m in milestones)


def finite(x):
    return math.isfinite(float(x))
