"""Plain-PyTorch BEVHeight (no mmcv / mmdet / mmdet3d), state-dict compatible with the released
BEVHeight Lightning checkpoints (keys under "model."; 1167 entries for R101, 861 for R50).

Spec: /work/shared/specs/bevheight.md §1, §3, §4, §6, §7.1-7.3, §11. Every size comes from a flat
config dict (keys = BevHeightConfig members in pro3d/bev/model.h); PRESETS holds the two DAIR
configs. Geometry / pooling come from p3d_ref.bev_geom (the geometry half) when it provides them,
else from the local fallbacks below that follow §5-§6 of the spec."""
import copy
import math

import torch
import torch.nn as nn
import torch.nn.functional as F
import torchvision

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
}
R50_128 = dict(copy.deepcopy(R101_256), img_depth=50, x_bound=[0.0, 102.4, 0.8], y_bound=[-51.2, 51.2, 0.8],
               coder_voxel_size=[0.2, 0.2])
PRESETS = {"r101_256x256": R101_256, "r50_128x128": R50_128}


def make_config(cfg=None):
    """Preset (key "preset", default r101_256x256) with the given keys merged over it."""
    cfg = dict(cfg or {})
    name = cfg.pop("preset", "r101_256x256")
    if name not in PRESETS:
        raise ValueError(f"unknown preset '{name}' (have {sorted(PRESETS)})")
    out = copy.deepcopy(PRESETS[name])
    unknown = set(cfg) - set(out)
    if unknown:
        raise ValueError(f"unknown config key(s) {sorted(unknown)}")
    out.update(copy.deepcopy(cfg))
    return out


# ---------------------------------------------------------------------------------------------
# ResNets (torchvision / mmdet names: conv1, bn1, layer{s}.{b}.conv1/bn1/..., downsample.0/1)

class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, inplanes, planes, stride=1, downsample=None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x):
        idt = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + idt)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, inplanes, planes, stride=1, downsample=None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride, 1, bias=False)  # pytorch style: stride on 3x3
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x):
        idt = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + idt)


RESNET_BLOCKS = {18: (BasicBlock, [2, 2, 2, 2]), 34: (BasicBlock, [3, 4, 6, 3]),
                 50: (Bottleneck, [3, 4, 6, 3]), 101: (Bottleneck, [3, 4, 23, 3]),
                 152: (Bottleneck, [3, 8, 36, 3])}


def make_layer(block, inplanes, planes, blocks, stride):
    down = None
    if stride != 1 or inplanes != planes * block.expansion:
        down = nn.Sequential(nn.Conv2d(inplanes, planes * block.expansion, 1, stride, bias=False),
                             nn.BatchNorm2d(planes * block.expansion))
    layers = [block(inplanes, planes, stride, down)]
    for _ in range(1, blocks):
        layers.append(block(planes * block.expansion, planes))
    return nn.Sequential(*layers)


class ResNet(nn.Module):
    """Stem conv1 7x7 s2 (+ maxpool unless with_maxpool=False), then len(blocks) stages of widths
    base * 2^s. forward returns every stage output."""

    def __init__(self, depth, base, in_channels=3, blocks=None, strides=None, with_maxpool=True):
        super().__init__()
        block, default_blocks = RESNET_BLOCKS[depth]
        blocks = blocks or default_blocks
        strides = strides or [1, 2, 2, 2][:len(blocks)]
        self.conv1 = nn.Conv2d(in_channels, base, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(base)
        self.relu = nn.ReLU(inplace=True)
        self.with_maxpool = with_maxpool
        inplanes = base
        self.num_stages = len(blocks)
        for s, (n, st) in enumerate(zip(blocks, strides)):
            planes = base * 2 ** s
            setattr(self, f"layer{s + 1}", make_layer(block, inplanes, planes, n, st))
            inplanes = planes * block.expansion

    def forward(self, x):
        x = self.relu(self.bn1(self.conv1(x)))
        if self.with_maxpool:
            x = F.max_pool2d(x, 3, 2, 1)
        outs = []
        for s in range(self.num_stages):
            x = getattr(self, f"layer{s + 1}")(x)
            outs.append(x)
        return outs


def img_channels(cfg):
    exp = RESNET_BLOCKS[cfg["img_depth"]][0].expansion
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
    """The 27-value HeightNet input (§4.1) from the mats dict (shapes as in §2.3) -> [B, 27]."""
    K = mats["intrin_mats"][:, 0, 0]
    ida = mats["ida_mats"][:, 0, 0]
    s2e = mats["sensor2ego_mats"][:, 0, 0, :3, :]
    bda = mats["bda_mat"]
    B = K.shape[0]
    v = torch.stack([K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2],
                     ida[:, 0, 0], ida[:, 0, 1], ida[:, 0, 3], ida[:, 1, 0], ida[:, 1, 1], ida[:, 1, 3],
                     bda[:, 0, 0], bda[:, 0, 1], bda[:, 1, 0], bda[:, 1, 1], bda[:, 2, 2]], dim=-1)
    return torch.cat([v, s2e.reshape(B, 12)], dim=-1)


# ---------------------------------------------------------------------------------------------
# Geometry / pooling: the geometry half's functions when available, else §5-§6 fallbacks.

def _frustum_fallback(cfg):
    fH, fW = cfg["final_h"] // cfg["downsample"], cfg["final_w"] // cfg["downsample"]
    dmin, dmax, D = cfg["d_bound"][0], cfg["d_bound"][1], int(cfg["d_bound"][2])
    k = torch.arange(D, dtype=torch.float64)
    d = (dmin + (dmax - dmin) * (k / D) ** 1.5).float().view(-1, 1, 1).expand(-1, fH, fW)
    xs = torch.linspace(0, cfg["final_w"] - 1, fW, dtype=torch.float).view(1, 1, fW).expand(D, fH, fW)
    ys = torch.linspace(0, cfg["final_h"] - 1, fH, dtype=torch.float).view(1, fH, 1).expand(D, fH, fW)
    return torch.stack((xs, ys, d, torch.ones_like(d)), -1)


def _geometry_fallback(frustum, mats):
    """-> xyz [B, N, D, fH, fW, 3] in the (bda-transformed) ego frame, float32 (§5.2 step by step)."""
    s2e, K, ida = mats["sensor2ego_mats"][:, 0], mats["intrin_mats"][:, 0], mats["ida_mats"][:, 0]
    s2v, href, bda = mats["sensor2virtual_mats"][:, 0], mats["reference_heights"][:, 0], mats["bda_mat"]
    B, N = s2e.shape[:2]
    pts = torch.inverse(ida).view(B, N, 1, 1, 1, 4, 4).matmul(frustum.unsqueeze(-1))
    height = -pts[..., 2, :] + href.view(B, N, 1, 1, 1, 1)
    pc = pts.clone()
    pc[..., 2, :] = 10
    pc = torch.cat((pc[..., :2, :] * pc[..., 2:3, :], pc[..., 2:, :]), 5)
    comb_v = s2v.matmul(torch.inverse(K))
    pv = comb_v.view(B, N, 1, 1, 1, 4, 4).matmul(pc)
    ratio = (height[..., 0] / pv[..., 1, 0]).unsqueeze(-1).unsqueeze(-1)
    p = pv * ratio
    p[..., 3, :] = 1
    comb_e = s2e.matmul(torch.inverse(s2v))
    p = comb_e.view(B, N, 1, 1, 1, 4, 4).matmul(p)
    p = bda.view(B, 1, 1, 1, 1, 4, 4).matmul(p)
    return p[..., :3, 0]


def _voxel_pool_fallback(geom_idx, feat, voxel_num):
    """geom_idx int [B, N, D, H, W, 3], feat [B, N, D, H, W, C] -> [B, C, Y, X] (sum per cell)."""
    B, C = feat.shape[0], feat.shape[-1]
    X, Y, Z = [int(v) for v in voxel_num]
    g = geom_idx.reshape(B, -1, 3).long()
    f = feat.reshape(B, -1, C)
    out = torch.zeros(B, Y * X, C, dtype=feat.dtype)
    for b in range(B):
        gx, gy, gz = g[b, :, 0], g[b, :, 1], g[b, :, 2]
        keep = (gx >= 0) & (gx < X) & (gy >= 0) & (gy < Y) & (gz >= 0) & (gz < Z)
        out[b].index_add_(0, (gy * X + gx)[keep], f[b][keep])
    return out.view(B, Y, X, C).permute(0, 3, 1, 2).contiguous()


def _geom_impl():
    try:
        from p3d_ref import bev_geom  # noqa: F401
    except ImportError:
        return None
    return bev_geom


class LSSFPN(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.cfg = cfg
        chans = img_channels(cfg)
        self.img_backbone = ResNet(cfg["img_depth"], cfg["img_base_width"])
        self.img_neck = SECONDFPN(chans, cfg["img_neck_out"], cfg["img_neck_strides"])
        self.height_net = HeightNet(cfg["img_neck_out"] * len(cfg["img_neck_strides"]), cfg["height_mid"],
                                    cfg["context_channels"], int(cfg["d_bound"][2]), cfg["dcn_groups"])
        xb, yb, zb = cfg["x_bound"], cfg["y_bound"], cfg["z_bound"]
        self.register_buffer("voxel_size", torch.Tensor([r[2] for r in [xb, yb, zb]]))
        self.register_buffer("voxel_coord", torch.Tensor([r[0] + r[2] / 2.0 for r in [xb, yb, zb]]))
        self.register_buffer("voxel_num", torch.LongTensor([(r[1] - r[0]) / r[2] for r in [xb, yb, zb]]))
        self.register_buffer("frustum", _frustum_fallback(cfg))
        self.D = int(cfg["d_bound"][2])
        self.C = cfg["context_channels"]

    def image_features(self, img):
        feats = self.img_backbone(img)
        return feats, self.img_neck(feats)

    def lift_pool(self, height_logits, context, mats):
        """height_logits [B, D, fH, fW], context [B, C, fH, fW] -> BEV [B, C, Y, X] (§4.3, §6)."""
        prob = height_logits.softmax(1)
        B, D, H, W = prob.shape
        feat = prob.unsqueeze(1) * context.unsqueeze(2)  # [B, C, D, H, W]
        feat = feat.view(B, 1, self.C, D, H, W).permute(0, 1, 3, 4, 5, 2)
        geom = _geometry_fallback(self.frustum, mats)
        idx = ((geom - (self.voxel_coord - self.voxel_size / 2.0)) / self.voxel_size).int()
        return prob, _voxel_pool_fallback(idx, feat.contiguous(), self.voxel_num)

    def forward(self, img, mats, taps=None):
        feats, neck = self.image_features(img)
        out = self.height_net(neck, camera_vector(mats))
        logits, context = out[:, :self.D], out[:, self.D:self.D + self.C]
        prob, bev = self.lift_pool(logits, context, mats)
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


class BEVHeight(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.cfg = cfg
        self.backbone = LSSFPN(cfg)
        self.head = BEVHeightHead(cfg)

    def forward(self, img, mats, taps=None):
        """img [B, 3, H, W] (S = N = 1 squeezed), mats as in §2.3 -> list per task of dicts."""
        return self.head(self.backbone(img, mats, taps), taps)


def randomize_(model, seed, std_scale=1.0):
    """Deterministic random weights with O(1) activations: He-scaled conv/linear weights, BN
    running stats and affine drawn around identity (randomised so that folding is tested)."""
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
            m.weight.data.copy_(1.0 + 0.2 * torch.randn(c, generator=g))
            m.bias.data.copy_(0.1 * torch.randn(c, generator=g))
            m.running_mean.copy_(0.1 * torch.randn(c, generator=g))
            m.running_var.copy_(0.5 + torch.rand(c, generator=g))
            m.num_batches_tracked.fill_(7)
        if isinstance(m, DCN):
            # offsets of a few pixels, so sampling points leave the grid and fall between pixels
            m.conv_offset.weight.data.mul_(0.3)
            m.conv_offset.bias.data.copy_(torch.randn(18, generator=g) * 1.5)
    return model
