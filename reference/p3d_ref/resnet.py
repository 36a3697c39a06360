"""ResNet-18/34/50/101/152 returning C2..C5, built from torchvision's own BasicBlock/Bottleneck
classes, so the state-dict names are torchvision's (conv1, bn1, layer1.0.conv1, ...,
layer1.0.downsample.0/1) without fc. `base_width` scales every stage (stage s has planes
base_width * 2^s; 64 = torchvision's resnetXX exactly), which lets goldens keep full depth at a
small size. mmdet options used by BEVHeight's BEV trunk: in_channels, num_stages, maxpool,
stem_channels, blocks / strides per stage. norm_layer swaps the BatchNorm (DINO's
FrozenBatchNorm2d); torchvision_init=False keeps PyTorch's default conv init (the models whose
weights are re-drawn by their own seeded init). The one ResNet of the reference: the layers
goldens, BEVHeight's image backbone, BEV trunk and HeightNet blocks, DINO's backbone body."""
import torch.nn as nn
from torchvision.models.resnet import BasicBlock, Bottleneck

BLOCKS = {18: (BasicBlock, [2, 2, 2, 2]), 34: (BasicBlock, [3, 4, 6, 3]), 50: (Bottleneck, [3, 4, 6, 3]),
          101: (Bottleneck, [3, 4, 23, 3]), 152: (Bottleneck, [3, 8, 36, 3])}


class ResNet(nn.Module):
    def __init__(self, depth=50, base_width=64, in_channels=3, bn_eps=1e-5, num_stages=4, maxpool=True,
                 stem_channels=0, blocks=None, strides=None, norm_layer=None, torchvision_init=True):
        super().__init__()
        if depth not in BLOCKS:
            raise ValueError(f"resnet depth must be one of {sorted(BLOCKS)} (got {depth})")
        block, layers = BLOCKS[depth]
        if blocks is not None:
            layers, num_stages = list(blocks), len(blocks)
        strides = list(strides) if strides is not None else [1, 2, 2, 2][:num_stages]
        norm = norm_layer or (lambda c: nn.BatchNorm2d(c, eps=bn_eps))
        stem = stem_channels or base_width
        self.num_stages = num_stages
        self.conv1 = nn.Conv2d(in_channels, stem, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = norm(stem)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1) if maxpool else None
        inplanes = stem
        self.channels = []
        for s in range(num_stages):
            planes, stride = base_width << s, strides[s]
            stage = []
            for b in range(layers[s]):
                st = stride if b == 0 else 1
                down = None
                if b == 0 and (st != 1 or inplanes != planes * block.expansion):
                    down = nn.Sequential(nn.Conv2d(inplanes, planes * block.expansion, 1, st, bias=False),
                                         norm(planes * block.expansion))
                stage.append(block(inplanes, planes, st, down, norm_layer=norm))
                inplanes = planes * block.expansion
            setattr(self, f"layer{s + 1}", nn.Sequential(*stage))
            self.channels.append(inplanes)
        if torchvision_init:
            for m in self.modules():
                if isinstance(m, nn.Conv2d):
                    nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x):
        x = self.relu(self.bn1(self.conv1(x)))
        if self.maxpool is not None:
            x = self.maxpool(x)
        outs = []
        for s in range(self.num_stages):
            x = getattr(self, f"layer{s + 1}")(x)
            outs.append(x)
        return outs


def check_torchvision_names():
    """ResNet(depth, 64) has exactly torchvision resnetXX's parameters (names and shapes), minus fc.
    Returns a list of problems (empty when they match)."""
    import torchvision
    problems = []
    for depth in sorted(BLOCKS):
        tv = getattr(torchvision.models, f"resnet{depth}")().state_dict()
        ours = ResNet(depth, 64).state_dict()
        tv = {k: tuple(v.shape) for k, v in tv.items() if not k.startswith("fc.")}
        ours = {k: tuple(v.shape) for k, v in ours.items()}
        if tv != ours:
            missing, extra = sorted(set(tv) - set(ours)), sorted(set(ours) - set(tv))
            shapes = [k for k in tv if k in ours and tv[k] != ours[k]]
            problems.append(f"resnet{depth}: missing {missing[:5]} extra {extra[:5]} shape {shapes[:5]}")
    return problems


if __name__ == "__main__":
    p = check_torchvision_names()
    print("\n".join(p) if p else "resnet names match torchvision for 18/34/50/101/152")
    raise SystemExit(1 if p else 0)
