"""DINO backbone pieces in plain PyTorch, with the released DINO code's module names:
FrozenBatchNorm2d, a torchvision-named ResNet body (p3d_ref.resnet: conv1/bn1/layer1..4, v1.5:
stride on the 3x3), and PositionEmbeddingSineHW (p3d_ref.attention's, DINO: normalize, scale
2*pi, temperature 20 on H and W, no -0.5)."""
import torch
import torch.nn as nn
import torch.nn.functional as F

from p3d_ref import attention as A
from p3d_ref import resnet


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


class ResNetBody(resnet.ResNet):
    """torchvision ResNet without avgpool/fc (DINO's IntermediateLayerGetter keeps only these),
    FrozenBatchNorm2d everywhere. forward returns the outputs of the stages listed in
    return_interm_indices (0 = layer1) and stops after the last of them."""

    DEPTHS = resnet.BLOCKS

    def __init__(self, depth, width, return_interm_indices):
        if depth not in self.DEPTHS:
            raise ValueError(f"backbone_depth must be one of {sorted(self.DEPTHS)}")
        super().__init__(depth, width, norm_layer=FrozenBatchNorm2d, torchvision_init=False)
        self.return_interm_indices = list(return_interm_indices)
        self.num_channels = [self.channels[i] for i in self.return_interm_indices]

    def forward(self, x):
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        outs = []
        for i in range(4):
            x = getattr(self, f"layer{i + 1}")(x)
            if i in self.return_interm_indices:
                outs.append(x)
            if i >= max(self.return_interm_indices):
                break
        return outs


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


class PositionEmbeddingSineHW(A.PositionEmbeddingSineHW):
    """DINO's sine PE with one temperature for H and W (normalize, scale 2 pi, no -0.5 offset)."""

    def __init__(self, num_pos_feats, temperature):
        super().__init__(num_pos_feats, temperature, temperature, normalize=True)


class Joiner(nn.Sequential):
    """backbone.0 = Backbone (backbone.0.body.*), backbone.1 = PositionEmbeddingSineHW (no params)."""

    def __init__(self, backbone, pos):
        super().__init__(backbone, pos)
        self.num_channels = backbone.num_channels

    def forward(self, x, mask):
        feats = self[0](x, mask)
        pos = [self[1](m).to(f.dtype) for f, m in feats]
        return feats, pos
