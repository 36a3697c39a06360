"""ViT backbone + SimpleFeaturePyramid for DINO (spec dino_sam.md A.15; docs/dino.md "ViT backbone").

Plain PyTorch, inference only. Module names (the engine reads the same, under backbone.0.):
  net.patch_embed.proj            Conv2d(3, D, patch, stride patch), bias
  net.pos_embed [1, 1 + G*G, D]   absolute table of the pretrained grid G x G, slot 0 = cls
  net.cls_token [1, 1, D]         only with vit_use_cls_token
  net.blocks.{i}.norm1 / attn.qkv / attn.proj / norm2 / mlp.fc1 / mlp.fc2   pre-norm block
  net.norm                        only with vit_final_norm
  simfp_{s}.{j}                   one pyramid branch per scale factor, s = log2(patch / scale):
                                  ConvT / LayerNorm / GELU / MaxPool ops, then Conv1x1 (no bias)
                                  + channel LayerNorm ({j}.weight, {j}.norm.*) and Conv3x3 p1
                                  (no bias) + channel LayerNorm
The table is interpolated bicubically (align_corners=False) to the frame's grid at every forward,
unless the grid equals G x G. LayerNorm eps 1e-6 everywhere (ViT and the pyramid), exact GELU,
global attention (no windows, no relative position terms)."""
import math

import torch
import torch.nn as nn
import torch.nn.functional as F

SCALES = (4.0, 2.0, 1.0, 0.5)


def check_vit_config(c):
    D, h = c["vit_dim"], c["vit_heads"]
    if D % h:
        raise ValueError(f"vit_dim {D} is not divisible by vit_heads {h}")
    p = c["vit_patch"]
    if p < 2 or p & (p - 1):
        raise ValueError("vit_patch must be a power of two >= 2")
    s = [float(v) for v in c["vit_scale_factors"]]
    if not s or any(v not in SCALES for v in s) or any(a <= b for a, b in zip(s, s[1:])):
        raise ValueError("vit_scale_factors must be a strictly decreasing list drawn from 4, 2, 1, 0.5")
    if 4.0 in s and D % 4:
        raise ValueError("vit_dim must be divisible by 4 for scale factor 4")
    if c["vit_top_block"] not in ("maxpool", "none"):
        raise ValueError("vit_top_block must be 'maxpool' or 'none'")


class ChannelLayerNorm(nn.Module):
    """LayerNorm over the channels of an NCHW map (detectron2 LayerNorm): biased variance."""

    def __init__(self, c, eps=1e-6):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(c))
        self.bias = nn.Parameter(torch.zeros(c))
        self.eps = eps

    def forward(self, x):
        return F.layer_norm(x.permute(0, 2, 3, 1), x.shape[1:2], self.weight, self.bias, self.eps).permute(0, 3, 1, 2)


class ConvNorm(nn.Conv2d):
    """Conv2d without bias followed by a channel LayerNorm held as .norm (names {j}.weight, {j}.norm.*)."""

    def __init__(self, cin, cout, k, padding=0):
        super().__init__(cin, cout, k, padding=padding, bias=False)
        self.norm = ChannelLayerNorm(cout)

    def forward(self, x):
        return self.norm(super().forward(x))


class Attention(nn.Module):
    def __init__(self, dim, heads):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x):  # x [B, N, D]
        B, N, D = x.shape
        dh = D // self.heads
        q, k, v = self.qkv(x).reshape(B, N, 3, self.heads, dh).permute(2, 0, 3, 1, 4)
        a = torch.softmax((q * dh ** -0.5) @ k.transpose(-2, -1), dim=-1)
        return self.proj((a @ v).transpose(1, 2).reshape(B, N, D))


class Mlp(nn.Module):
    def __init__(self, dim, hidden):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x)))


class Block(nn.Module):
    def __init__(self, dim, heads, hidden):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, hidden)

    def forward(self, x):
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class PatchEmbed(nn.Module):
    def __init__(self, patch, dim):
        super().__init__()
        self.proj = nn.Conv2d(3, dim, patch, patch)


def interp_pos(table, grid, gh, gw):
    """table [1 + G*G, D] (slot 0 = cls) -> grid part [gh*gw, D]: bicubic, align_corners=False,
    skipped when (gh, gw) == (G, G)."""
    D = table.shape[-1]
    g = table[1:].reshape(1, grid, grid, D).permute(0, 3, 1, 2)
    if (gh, gw) != (grid, grid):
        g = F.interpolate(g, size=(gh, gw), mode="bicubic", align_corners=False)
    return g.permute(0, 2, 3, 1).reshape(gh * gw, D)


class ViT(nn.Module):
    def __init__(self, c):
        super().__init__()
        D = c["vit_dim"]
        self.patch = c["vit_patch"]
        self.grid = c["vit_pretrain_grid"]
        self.patch_embed = PatchEmbed(self.patch, D)
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + self.grid ** 2, D))
        self.use_cls = bool(c["vit_use_cls_token"])
        if self.use_cls:
            self.cls_token = nn.Parameter(torch.zeros(1, 1, D))
        self.blocks = nn.ModuleList([Block(D, c["vit_heads"], c["vit_mlp_dim"]) for _ in range(c["vit_depth"])])
        self.norm = nn.LayerNorm(D, eps=1e-6) if c["vit_final_norm"] else None

    def forward(self, x, taps=None):
        H, W = x.shape[-2:]
        if H % self.patch or W % self.patch:
            raise ValueError(f"ViT input {H}x{W} is not a multiple of the patch size {self.patch}")
        t = self.patch_embed.proj(x)  # [1, D, gh, gw]
        _, D, gh, gw = t.shape
        pos = interp_pos(self.pos_embed[0], self.grid, gh, gw)
        t = t.flatten(2).transpose(1, 2) + pos[None]
        if self.use_cls:
            t = torch.cat([self.cls_token + self.pos_embed[:, :1], t], 1)
        if taps is not None:
            taps["vit_pos"] = pos[None]
            taps["vit_tokens"] = t
        for blk in self.blocks:
            t = blk(t)
        if self.norm is not None:
            t = self.norm(t)
        if self.use_cls:
            t = t[:, 1:]
        out = t.transpose(1, 2).reshape(t.shape[0], D, gh, gw)
        if taps is not None:
            taps["vit_out"] = out
        return out


def branch_ops(scale, D):
    """The scale-specific ops of one pyramid branch and their output width."""
    if scale == 4.0:
        return [nn.ConvTranspose2d(D, D // 2, 2, 2), ChannelLayerNorm(D // 2), nn.GELU(),
                nn.ConvTranspose2d(D // 2, D // 4, 2, 2)], D // 4
    if scale == 2.0:
        return [nn.ConvTranspose2d(D, D // 2, 2, 2)], D // 2
    if scale == 1.0:
        return [], D
    return [nn.MaxPool2d(2, 2)], D


class ViTBackbone(nn.Module):
    """backbone.0 of the ViT DINO: net (the ViT) + simfp_{s} branches (+ p6 = max_pool(p_last, 1, 2)
    with vit_top_block "maxpool"). forward(x, mask) -> [(map, mask)] like dino_backbone.Backbone."""

    def __init__(self, c):
        super().__init__()
        check_vit_config(c)
        D, C = c["vit_dim"], c["vit_sfp_channels"]
        self.net = ViT(c)
        self.scales = [float(v) for v in c["vit_scale_factors"]]
        self.stages = []
        for s in self.scales:
            ops, od = branch_ops(s, D)
            stage = int(round(math.log2(c["vit_patch"] / s)))
            self.add_module(f"simfp_{stage}", nn.Sequential(*ops, ConvNorm(od, C, 1), ConvNorm(C, C, 3, 1)))
            self.stages.append(stage)
        self.top_block = c["vit_top_block"] == "maxpool"
        self.num_channels = [C] * (len(self.scales) + (1 if self.top_block else 0))

    def forward(self, x, mask, taps=None):
        f = self.net(x, taps)
        outs = [getattr(self, f"simfp_{s}")(f) for s in self.stages]
        if self.top_block:
            outs.append(F.max_pool2d(outs[-1], kernel_size=1, stride=2, padding=0))
        res = []
        for o in outs:
            m = F.interpolate(mask[None].float(), size=o.shape[-2:]).to(torch.bool)[0]
            res.append((o, m))
        return res
