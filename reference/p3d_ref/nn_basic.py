"""Plain-PyTorch reference of the engine's foundation layers (layers/*.h): conv/deconv with an
optional BatchNorm and ReLU, pooling, element-wise ops, concat and upsampling. Module attribute
names ("conv", "bn") are the state-dict names the C++ golden runners read.

Nothing here re-implements PyTorch maths: the modules are thin wrappers over torch.nn /
torch.nn.functional, so the goldens are PyTorch's own semantics."""
import torch
import torch.nn as nn
import torch.nn.functional as F


def randomize_bn(module, gen):
    """Gives every BatchNorm non-trivial affine parameters and running statistics (a fresh BN
    has mean 0 / var 1, which would hide a wrong fold)."""
    for m in module.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            c = m.num_features
            m.weight.data.copy_(torch.rand(c, generator=gen) * 0.8 + 0.4)
            m.bias.data.copy_(torch.randn(c, generator=gen) * 0.1)
            m.running_mean.copy_(torch.randn(c, generator=gen) * 0.2)
            m.running_var.copy_(torch.rand(c, generator=gen) * 1.5 + 0.25)
            m.num_batches_tracked.fill_(7)


class ConvBNAct(nn.Module):
    """conv (nn.Conv2d or nn.ConvTranspose2d) -> optional BatchNorm2d(eps) -> optional ReLU,
    with an optional residual added after BN and before the activation."""

    def __init__(self, cin, cout, k, stride=1, padding=0, dilation=1, groups=1, bias=True, bn=False,
                 bn_eps=1e-5, act="none", transposed=False, output_padding=0):
        super().__init__()
        if transposed:
            self.conv = nn.ConvTranspose2d(cin, cout, k, stride, padding, output_padding, groups, bias, dilation)
        else:
            self.conv = nn.Conv2d(cin, cout, k, stride, padding, dilation, groups, bias)
        self.bn = nn.BatchNorm2d(cout, eps=bn_eps) if bn else None
        assert act in ("none", "relu")
        self.act = act

    def forward(self, x, residual=None):
        y = self.conv(x)
        if self.bn is not None:
            y = self.bn(y)
        if residual is not None:
            y = y + residual
        return F.relu(y) if self.act == "relu" else y


def upsample(x, mode, size=None, scale_factor=None, align_corners=None):
    """F.interpolate exactly as model code calls it (recompute_scale_factor left at None, so a
    scale_factor is passed to the kernel as given)."""
    if mode == "nearest":
        return F.interpolate(x, size=size, scale_factor=scale_factor, mode="nearest")
    return F.interpolate(x, size=size, scale_factor=scale_factor, mode="bilinear", align_corners=align_corners)
