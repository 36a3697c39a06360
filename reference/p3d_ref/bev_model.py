"""Plain-PyTorch BEVHeight (no mmcv / mmdet / mmdet3d), state-dict compatible with the released
BEVHeight Lightning checkpoints (keys under "model."; 1167 entries for R101, 861 for R50).

Graph and state-dict names: docs/bevheight.md. Every size comes from a flat
config dict (keys = BevHeightConfig members in pro3d/models/bev/model.h); PRESETS holds the two DAIR
configs. Geometry / voxel ids / pooling / the camera vector come from p3d_ref.bev_geom (the
geometry half's reference)."""
import copy
import math

import torch
import torch.nn as nn
import torch.nn.functional as F
import torchvision

from p3d_ref import bev_geom
from p3d_ref import resnet
from p3d_ref.resnet import BasicBlock

R101_256 = {
    "img_depth": 101, "img_base_width": 64,
    "img_neck_strides": [0.25, 0.5, 1, 2], "img_neck_out": 128,
    "final_h": 864, "final_w": 1536, "downsample": 16,
    "x_bound": [0.0, 102.4, 0.4], "y_bound": [-51.2, 51.2, 0.4], "z_bound": [-5.0, 3.0, 8.0],
    "d_bound": [-2.0, 0.0, 90],
    "height_mid": 512, "context_channels": 80, "dcn_groups": 4,
    "bev_blocks": [2, 2, 2], "bev_strides": [1, 2, 2], "bev_base": 160,
    "bev_neck_strides": [1, 2, 4, 8], "bev_neck_out": 64,
    "share_conv": 64, "head_conv": 64,
    "tasks": [["car"], ["truck", "construction_vehicle"], ["bus", "trailer"], ["barrier"],
              ["motorcycle", "bicycle"], ["pedestrian", "traffic_cone"]],
    "pc_range_xy": [0.0, -51.2], "coder_voxel_size": [0.1, 0.1], "out_size_factor": 4,
    "post_center_range": [0.0, -61.2, -10.0, 122.4, 61.2, 10.0], "max_num": 500,
    "score_threshold": 0.1, "min_radius": [4, 12, 10, 1, 0.85, 0.175], "post_max_size": 83,
    # the paper's "BEVHeight w/ scene prior": a 6-channel stem taking the frame and the camera's
    # scene prior (Pro3D's input); false for every released checkpoint
    "use_prior": False,
}
R50_128 = dict(copy.deepcopy(R101_256), img_depth=50, x_bound=[0.0, 102.4, 0.8], y_bound=[-51.2, 51.2, 0.8],
               coder_voxel_size=[0.2, 0.2])
PRESETS = {"r101_256x256": R101_256, "r50_128x128": R50_128}


def make_config(cfg=None, presets=None, default="r101_256x256"):
    """Preset (key "preset", default r101_256x256) with the given keys merged over it. presets /
    default: another model's preset table (p3d_ref.pro3d_model)."""
    presets = PRESETS if presets is None else presets
    cfg = dict(cfg or {})
    name = cfg.pop("preset", default)
    if name not in presets:
        raise ValueError(f"unknown preset '{name}' (have {sorted(presets)})")
    out = copy.deepcopy(presets[name])
    unknown = set(cfg) - set(out)
    if unknown:
        raise ValueError(f"unknown config key(s) {sorted(unknown)}")
    out.update(copy.deepcopy(cfg))
    return out


# ---------------------------------------------------------------------------------------------
# ResNets: p3d_ref.resnet (torchvision / mmdet names: conv1, bn1, layer{s}.{b}.conv1/bn1/...,
# downsample.0/1), PyTorch's default init (randomize_ re-draws every weight).

def ResNet(depth, base, in_channels=3, blocks=None, strides=None, with_maxpool=True):
    """Stem conv1 7x7 s2 (+ maxpool unless with_maxpool=False), then len(blocks) stages of widths
    base * 2^s. forward returns every stage output."""
    return resnet.ResNet(depth, base, in_channels, maxpool=with_maxpool, blocks=blocks, strides=strides,
                         torchvision_init=False)


def image_input(cfg, img, prior, graph):
    """The stem's input: img [B, 3, H, W] alone, or with the scene prior [B, 3, H, W] (preprocessed
    as the frame) concatenated after it when cfg["use_prior"] (a key absent = false). Raises
    ValueError for a prior given to a model without use_prior or missing for one with it."""
    if cfg.get("use_prior", False):
        if prior is None:
            raise ValueError(f"{graph}: the model uses a scene prior (use_prior) and the frame has none")
        if prior.shape != img.shape:
            raise ValueError(f"{graph}: prior {list(prior.shape)} and frame {list(img.shape)} differ in shape")
        return torch.cat([img, prior], 1)
    if prior is not None:
        raise ValueError(f"{graph}: a prior was given to a model without use_prior")
    return img


def img_channels(cfg):
    exp = resnet.BLOCKS[cfg["img_depth"]][0].expansion
    return [cfg["img_base_width"] * exp * 2 ** i for i in range(4)]


# ---------------------------------------------------------------------------------------------
# SECONDFPN (mmdet3d): per level (Conv2d k=s=1/x for x<1 | ConvTranspose2d k=s=x for x>=1, no bias)
# -> BN(eps 1e-3) -> ReLU, outputs concatenated.

class SECONDFPN(nn.Module):
    def __init__(self, in_channels, out_channels, strides):
        super().__init__()
        blocks = []
        for cin, st in zip(in_channels, strides):
            if st >= 1:
                k = int(round(st))
                up = nn.ConvTranspose2d(cin, out_channels, k, k, bias=False)
            else:
                k = int(round(1 / st))
                up = nn.Conv2d(cin, out_channels, k, k, bias=False)
            blocks.append(nn.Sequential(up, nn.BatchNorm2d(out_channels, eps=1e-3, momentum=0.01), nn.ReLU(inplace=True)))
        self.deblocks = nn.ModuleList(blocks)

    def forward(self, xs):
        return torch.cat([d(x) for d, x in zip(self.deblocks, xs)], dim=1)


# ---------------------------------------------------------------------------------------------
# HeightNet (BEVHeight layers/backbones/lss_fpn.py, = BEVDepth's DepthNet with a separate
# height_layer)

class Mlp(nn.Module):
    def __init__(self, cin, hidden, cout):
        super().__init__()
        self.fc1 = nn.Linear(cin, hidden)
        self.act = nn.ReLU()
        self.drop1 = nn.Dropout(0.0)
        self.fc2 = nn.Linear(hidden, cout)
        self.drop2 = nn.Dropout(0.0)

    def forward(self, x):
        return self.drop2(self.fc2(self.drop1(self.act(self.fc1(x)))))


class SELayer(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.conv_reduce = nn.Conv2d(c, c, 1, bias=True)
        self.act1 = nn.ReLU()
        self.conv_expand = nn.Conv2d(c, c, 1, bias=True)
        self.gate = nn.Sigmoid()

    def forward(self, x, x_se):
        return x * self.gate(self.conv_expand(self.act1(self.conv_reduce(x_se))))


class _ASPPModule(nn.Module):
    def __init__(self, cin, cout, k, pad, dil):
        super().__init__()
        self.atrous_conv = nn.Conv2d(cin, cout, k, 1, pad, dil, bias=False)
        self.bn = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU()

    def forward(self, x):
        return self.relu(self.bn(self.atrous_conv(x)))


class ASPP(nn.Module):
    def __init__(self, cin, mid):
        super().__init__()
        self.aspp1 = _ASPPModule(cin, mid, 1, 0, 1)
        self.aspp2 = _ASPPModule(cin, mid, 3, 6, 6)
        self.aspp3 = _ASPPModule(cin, mid, 3, 12, 12)
        self.aspp4 = _ASPPModule(cin, mid, 3, 18, 18)
        self.global_avg_pool = nn.Sequential(nn.AdaptiveAvgPool2d((1, 1)), nn.Conv2d(cin, mid, 1, bias=False),
                                             nn.BatchNorm2d(mid), nn.ReLU())
        self.conv1 = nn.Conv2d(mid * 5, mid, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(mid)
        self.relu = nn.ReLU()
        self.dropout = nn.Dropout(0.5)

    def forward(self, x):
        x1, x2, x3, x4 = self.aspp1(x), self.aspp2(x), self.aspp3(x), self.aspp4(x)
        x5 = F.interpolate(self.global_avg_pool(x), size=x4.shape[2:], mode="bilinear", align_corners=True)
        x = torch.cat((x1, x2, x3, x4, x5), dim=1)
        return self.dropout(self.relu(self.bn1(self.conv1(x))))


class DCN(nn.Module):
    """mmcv DeformConv2dPack: DCNv1 (no mask), deform_groups 1, offsets (dy, dx) per tap from
    conv_offset; the deformable conv itself has no bias."""

    def __init__(self, c, groups):
        super().__init__()
        self.groups = groups
        self.weight = nn.Parameter(torch.empty(c, c // groups, 3, 3))
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        self.conv_offset = nn.Conv2d(c, 18, 3, 1, 1, bias=True)

    def forward(self, x):
        off = self.conv_offset(x)
        return torchvision.ops.deform_conv2d(x, off, self.weight, None, stride=1, padding=1, dilation=1)


class HeightNet(nn.Module):
    def __init__(self, cin, mid, context, bins, groups):
        super().__init__()
        self.reduce_conv = nn.Sequential(nn.Conv2d(cin, mid, 3, 1, 1), nn.BatchNorm2d(mid), nn.ReLU(inplace=True))
        self.context_conv = nn.Conv2d(mid, context, 1)
        self.bn = nn.BatchNorm1d(27)
        self.height_mlp = Mlp(27, mid, mid)
        self.height_se = SELayer(mid)
        self.context_mlp = Mlp(27, mid, mid)
        self.context_se = SELayer(mid)
        self.height_conv = nn.Sequential(BasicBlock(mid, mid), BasicBlock(mid, mid), BasicBlock(mid, mid),
                                         ASPP(mid, mid), DCN(mid, groups))
        self.height_layer = nn.Conv2d(mid, bins, 1)

    def forward(self, x, cam_vec):
        """x [B, cin, fH, fW], cam_vec [B, 27] -> [B, bins + context, fH, fW]"""
        mlp_in = self.bn(cam_vec)
        x = self.reduce_conv(x)
        context = self.context_conv(self.context_se(x, self.context_mlp(mlp_in)[..., None, None]))
        h = self.height_se(x, self.height_mlp(mlp_in)[..., None, None])
        h = self.height_layer(self.height_conv(h))
        return torch.cat([h, context], dim=1)


def camera_vector(mats):
    """The 27-value HeightNet input (docs/bevheight-io.md) of camera 0 from the mats dict -> [B, 27]."""
    m = mats_4x4(mats)
    return bev_geom.camera_mlp_input(m["sensor2ego"], m["intrin"], m["ida"], m["bda"])[:, 0]


# ---------------------------------------------------------------------------------------------
# Geometry / pooling: the geometry half's reference (p3d_ref.bev_geom; docs/bevheight-io.md, 3-4).

def mats_4x4(mats):
    """BEVHeight's mats dict (B, S=1, N, 4, 4) / reference_heights (B, S=1, N) -> bev_geom's (B, N, ...)."""
    return dict(sensor2ego=mats["sensor2ego_mats"][:, 0], intrin=mats["intrin_mats"][:, 0],
                ida=mats["ida_mats"][:, 0], sensor2virtual=mats["sensor2virtual_mats"][:, 0],
                reference_heights=mats["reference_heights"][:, 0], bda=mats["bda_mat"])


def geometry(frustum, mats):
    m = mats_4x4(mats)
    return bev_geom.get_geometry(frustum, m["sensor2ego"], m["sensor2virtual"], m["intrin"], m["ida"],
                                 m["reference_heights"], m["bda"])


class LSSFPN(nn.Module):
    def __init__(self, cfg, in_channels=3):
        super().__init__()
        self.cfg = cfg
        chans = img_channels(cfg)
        self.img_backbone = ResNet(cfg["img_depth"], cfg["img_base_width"], in_channels=in_channels)
        self.img_neck = SECONDFPN(chans, cfg["img_neck_out"], cfg["img_neck_strides"])
        self.height_net = HeightNet(cfg["img_neck_out"] * len(cfg["img_neck_strides"]), cfg["height_mid"],
                                    cfg["context_channels"], int(cfg["d_bound"][2]), cfg["dcn_groups"])
        xb, yb, zb = cfg["x_bound"], cfg["y_bound"], cfg["z_bound"]
        size, coord, num = bev_geom.voxel_params(xb, yb, zb)
        self.register_buffer("voxel_size", size)
        self.register_buffer("voxel_coord", coord)
        self.register_buffer("voxel_num", num)
        self.register_buffer("frustum", bev_geom.create_frustum((cfg["final_h"], cfg["final_w"]), cfg["downsample"],
                                                               cfg["d_bound"]))
        self.D = int(cfg["d_bound"][2])
        self.C = cfg["context_channels"]

    def image_features(self, img):
        feats = self.img_backbone(img)
        return feats, self.img_neck(feats)

    def lift_pool(self, height_logits, context, mats, geom=None):
        """height_logits [B, D, fH, fW], context [B, C, fH, fW] -> BEV [B, C, Y, X] (docs/bevheight-io.md).
        geom: ego xyz [B, 1, D, fH, fW, 3] (default: from mats)."""
        prob = height_logits.softmax(1)
        if geom is None:
            geom = geometry(self.frustum, mats)
        ids = bev_geom.voxel_ids(geom, self.voxel_size, self.voxel_coord)
        return prob, bev_geom.lift_and_pool(prob, context, ids, self.voxel_num)

    def forward(self, img, mats, taps=None, geom=None):
        feats, neck = self.image_features(img)
        out = self.height_net(neck, camera_vector(mats))
        logits, context = out[:, :self.D], out[:, self.D:self.D + self.C]
        prob, bev = self.lift_pool(logits, context, mats, geom)
        if taps is not None:
            taps.update({f"c{i + 2}": f for i, f in enumerate(feats)})
            taps.update(img_neck=neck, height_logits=logits, context=context, height_prob=prob, bev=bev)
        return bev


# ---------------------------------------------------------------------------------------------
# BEVHeightHead: trunk (mmdet ResNet BasicBlock, no maxpool) + SECONDFPN + CenterHead

class ConvModule(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 3, 1, 1, bias=False)
        self.bn = nn.BatchNorm2d(cout)
        self.activate = nn.ReLU(inplace=True)

    def forward(self, x):
        return self.activate(self.bn(self.conv(x)))


BRANCHES = [("reg", 2), ("height", 1), ("dim", 3), ("rot", 2), ("vel", 2)]  # + ("heatmap", n_cls)


class SeparateHead(nn.Module):
    def __init__(self, cin, head_conv, n_cls):
        super().__init__()
        self.names = [b for b, _ in BRANCHES] + ["heatmap"]
        for name, k in BRANCHES + [("heatmap", n_cls)]:
            setattr(self, name, nn.Sequential(ConvModule(cin, head_conv), nn.Conv2d(head_conv, k, 3, 1, 1, bias=True)))

    def forward(self, x):
        return {n: getattr(self, n)(x) for n in self.names}


class BEVHeightHead(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        C, base = cfg["context_channels"], cfg["bev_base"]
        self.trunk = ResNet(18, base, in_channels=C, blocks=cfg["bev_blocks"], strides=cfg["bev_strides"],
                            with_maxpool=False)
        chans = [C] + [base * 2 ** s for s in range(len(cfg["bev_blocks"]))]
        self.neck = SECONDFPN(chans, cfg["bev_neck_out"], cfg["bev_neck_strides"])
        self.shared_conv = ConvModule(cfg["bev_neck_out"] * len(chans), cfg["share_conv"])
        self.task_heads = nn.ModuleList([SeparateHead(cfg["share_conv"], cfg["head_conv"], len(t))
                                         for t in cfg["tasks"]])

    def forward(self, bev, taps=None):
        outs = [bev] + self.trunk(bev)
        neck = self.neck(outs)
        shared = self.shared_conv(neck)
        if taps is not None:
            taps.update({f"trunk{i}": o for i, o in enumerate(outs[1:])})
            taps.update(bev_neck=neck, shared=shared)
        return [t(shared) for t in self.task_heads]


def decode_cfg(mc):
    """bev_geom.get_bboxes's decoding config from a model config."""
    return dict(pc_range_xy=mc["pc_range_xy"], voxel_size=mc["coder_voxel_size"], out_size_factor=mc["out_size_factor"],
                max_num=mc["max_num"], score_threshold=mc["score_threshold"],
                post_center_range=mc["post_center_range"], min_radius=mc["min_radius"],
                post_max_size=mc["post_max_size"], task_classes=[len(t) for t in mc["tasks"]], norm_bbox=True)


class BEVHeight(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        if not isinstance(cfg.get("use_prior", False), bool):
            raise ValueError(f"config key 'use_prior': must be true or false, got {cfg['use_prior']!r}")
        self.cfg = cfg
        self.backbone = LSSFPN(cfg, in_channels=6 if cfg.get("use_prior", False) else 3)
        self.head = BEVHeightHead(cfg)

    def forward(self, img, mats, taps=None, geom=None, prior=None):
        """img [B, 3, H, W] (S = N = 1 squeezed), mats as in camera_vector, prior [B, 3, H, W] the
        scene prior (use_prior only, else None) -> list per task of dicts."""
        x = image_input(self.cfg, img, prior, "BEVHeight")
        return self.head(self.backbone(x, mats, taps, geom), taps)


def randomize_(model, seed, std_scale=1.0, bn_gamma=0.5):
    """Deterministic random weights with O(1) activations: He-scaled conv/linear weights, BN
    running stats and affine randomised (so that folding is tested), BN gamma around bn_gamma
    (< 1 keeps residual stacks from growing)."""
    g = torch.Generator().manual_seed(seed)
    for name, m in model.named_modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)) or isinstance(m, DCN):
            w = m.weight
            if isinstance(m, nn.ConvTranspose2d):
                fan = w.shape[0] * w.shape[2] * w.shape[3] / (w.shape[2] * w.shape[3])  # each output sees cin taps
            else:
                fan = w[0].numel()
            w.data.copy_(torch.randn(w.shape, generator=g) * std_scale * math.sqrt(2.0 / fan))
            if getattr(m, "bias", None) is not None:
                m.bias.data.copy_(torch.randn(m.bias.shape, generator=g) * 0.1)
        if isinstance(m, (nn.BatchNorm1d, nn.BatchNorm2d)):
            c = m.num_features
            m.weight.data.copy_(bn_gamma * (1.0 + 0.2 * torch.randn(c, generator=g)))
            m.bias.data.copy_(0.1 * torch.randn(c, generator=g))
            m.running_mean.copy_(0.1 * torch.randn(c, generator=g))
            m.running_var.copy_(0.5 + torch.rand(c, generator=g))
            m.num_batches_tracked.fill_(7)
        if isinstance(m, DCN):
            # offsets of a few pixels, so sampling points leave the grid and fall between pixels
            m.conv_offset.weight.data.mul_(0.3)
            m.conv_offset.bias.data.copy_(torch.randn(18, generator=g) * 1.5)
    return model
