"""DINO backbone pieces in plain PyTorch, with the released DINO code's module names:
FrozenBatchNorm2d, a torchvision-named ResNet body (conv1/bn1/layer1..4, v1.5: stride on the 3x3),
and PositionEmbeddingSineHW (DINO: normalize, scale 2*pi, temperature 20 on H and W, no -0.5)."""
import math

import torch
import torch.nn as nn
import torch.nn.functional as F


class FrozenBatchNorm2d(nn.Module):
    """BatchNorm2d with fixed statistics (DINO util/misc.py): y = x * s + (b - rm * s),
    s = w * rsqrt(rv + eps). Buffers only; num_batches_tracked is dropped on load, as DINO does."""

    def __init__(self, n, eps=1e-5):
        super().__init__()
        self.register_buffer("weight", torch.ones(n))
        self.register_buffer("bias", torch.zeros(n))
        self.register_buffer("running_mean", torch.zeros(n))
        self.register_buffer("running_var", torch.ones(n))
        self.eps = eps

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys,
                              unexpected_keys, error_msgs):
        state_dict.pop(prefix + "num_batches_tracked", None)
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys,
                                      unexpected_keys, error_msgs)

    def forward(self, x):
        w = self.weight.reshape(1, -1, 1, 1)
        b = self.bias.reshape(1, -1, 1, 1)
        rv = self.running_var.reshape(1, -1, 1, 1)
        rm = self.running_mean.reshape(1, -1, 1, 1)
        scale = w * (rv + self.eps).rsqrt()
        bias = b - rm * scale
        return x * scale + bias


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, cin, width, stride):
        super().__init__()
        cout = width * self.expansion
        self.conv1 = nn.Conv2d(cin, width, 3, stride, 1, bias=False)
        self.bn1 = FrozenBatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, 1, 1, bias=False)
        self.bn2 = FrozenBatchNorm2d(width)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), FrozenBatchNorm2d(cout))

    def forward(self, x):
        idt = x if self.downsample is None else self.downsample(x)
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + idt)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin, width, stride):
        super().__init__()
        cout = width * self.expansion
        self.conv1 = nn.Conv2d(cin, width, 1, bias=False)
        self.bn1 = FrozenBatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, stride, 1, bias=False)  # torchvision v1.5
        self.bn2 = FrozenBatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, cout, 1, bias=False)
        self.bn3 = FrozenBatchNorm2d(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), FrozenBatchNorm2d(cout))

    def forward(self, x):
        idt = x if self.downsample is None else self.downsample(x)
        y = F.relu(self.bn1(self.conv1(x)))
        y = F.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return F.relu(y + idt)


class ResNetBody(nn.Module):
    """torchvision ResNet without avgpool/fc (DINO's IntermediateLayerGetter keeps only these).
    forward returns the outputs of the stages listed in return_interm_indices (0 = layer1)."""

    DEPTHS = {18: (BasicBlock, [2, 2, 2, 2]), 34: (BasicBlock, [3, 4, 6, 3]), 50: (Bottleneck, [3, 4, 6, 3]),
              101: (Bottleneck, [3, 4, 23, 3]), 152: (Bottleneck, [3, 8, 36, 3])}

    def __init__(self, depth, width, return_interm_indices):
        super().__init__()
        if depth not in self.DEPTHS:
            raise ValueError(f"backbone_depth must be one of {sorted(self.DEPTHS)}")
        blk, layers = self.DEPTHS[depth]
        self.conv1 = nn.Conv2d(3, width, 7, 2, 3, bias=False)
        self.bn1 = FrozenBatchNorm2d(width)
        cin = width
        self.channels = []
        for i, n in enumerate(layers):
            w = width * (2 ** i)
            blocks = []
            for b in range(n):
                blocks.append(blk(cin, w, 2 if (b == 0 and i > 0) else 1))
                cin = w * blk.expansion
            setattr(self, f"layer{i + 1}", nn.Sequential(*blocks))
            self.channels.append(cin)
        self.return_interm_indices = list(return_interm_indices)
        self.num_channels = [self.channels[i] for i in self.return_interm_indices]

    def forward(self, x):
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.max_pool2d(x, 3, 2, 1)
        outs = []
        for i in range(4):
            x = getattr(self, f"layer{i + 1}")(x)
            if i in self.return_interm_indices:
                outs.append(x)
            if i >= max(self.return_interm_indices):
                break
        return outs


def sine_pos_embed_hw(mask, num_pos_feats, temperature_h, temperature_w, offset=0.0):
    """PositionEmbeddingSineHW.forward (DINO), mask (bs, H, W) bool True = padding
    -> (bs, 2*num_pos_feats, H, W): channels [0, F) = y, [F, 2F) = x, interleaved sin/cos."""
    scale = 2 * math.pi
    not_mask = ~mask
    y_embed = not_mask.cumsum(1, dtype=torch.float32)
    x_embed = not_mask.cumsum(2, dtype=torch.float32)
    eps = 1e-6
    y_embed = (y_embed - offset) / (y_embed[:, -1:, :] + eps) * scale
    x_embed = (x_embed - offset) / (x_embed[:, :, -1:] + eps) * scale
    dim_tx = torch.arange(num_pos_feats, dtype=torch.float32)
    dim_tx = temperature_w ** (2 * (dim_tx // 2) / num_pos_feats)
    pos_x = x_embed[:, :, :, None] / dim_tx
    dim_ty = torch.arange(num_pos_feats, dtype=torch.float32)
    dim_ty = temperature_h ** (2 * (dim_ty // 2) / num_pos_feats)
    pos_y = y_embed[:, :, :, None] / dim_ty
    pos_x = torch.stack((pos_x[:, :, :, 0::2].sin(), pos_x[:, :, :, 1::2].cos()), dim=4).flatten(3)
    pos_y = torch.stack((pos_y[:, :, :, 0::2].sin(), pos_y[:, :, :, 1::2].cos()), dim=4).flatten(3)
    return torch.cat((pos_y, pos_x), dim=3).permute(0, 3, 1, 2)


class Backbone(nn.Module):
    """DINO's Backbone: holds `body` so that names read backbone.0.body.*"""

    def __init__(self, cfg):
        super().__init__()
        self.body = ResNetBody(cfg["backbone_depth"], cfg["backbone_width"],
                               cfg["return_interm_indices"])
        self.num_channels = self.body.num_channels

    def forward(self, x, mask):
        outs = []
        for f in self.body(x):
            m = F.interpolate(mask[None].float(), size=f.shape[-2:]).to(torch.bool)[0]
            outs.append((f, m))
        return outs


class PositionEmbeddingSineHW(nn.Module):
    def __init__(self, num_pos_feats, temperature):
        super().__init__()
        self.num_pos_feats = num_pos_feats
        self.temperature = temperature

    def forward(self, mask):
        return sine_pos_embed_hw(mask, self.num_pos_feats, self.temperature, self.temperature)


class Joiner(nn.Sequential):
    """backbone.0 = Backbone (backbone.0.body.*), backbone.1 = PositionEmbeddingSineHW (no params)."""

    def __init__(self, backbone, pos):
        super().__init__(backbone, pos)
        self.num_channels = backbone.num_channels

    def forward(self, x, mask):
        feats = self[0](x, mask)
        pos = [self[1](m).to(f.dtype) for f, m in feats]
        return feats, pos
