"""Golden graphs of the foundation layers (layers/*.h) and the ResNets (layers/resnet.h).

Every graph reads its input channel count / sizes from the input shape, everything else from
the config. Weights are random (seeded), BatchNorms get random running statistics
(nn_basic.randomize_bn). Inputs are "in/x" (plus "in/residual", "in/b", "in/x1".. where noted);
outputs "out/y", or "out/c2".."out/c5" for ResNets."""
import torch

from p3d_ref import nn_basic as B
from p3d_ref.graphs import Graph
from p3d_ref.resnet import ResNet


def _gen(seed, k=0):
    return torch.Generator().manual_seed(seed * 1000 + k)


def _randn(shape, seed, k):
    return torch.randn(*shape, generator=_gen(seed, k))


def _weights(m):
    return {k: v.clone() for k, v in m.state_dict().items()}


def _pair(v):
    return list(v) if isinstance(v, (list, tuple)) else [v, v]


def _init_params(m, seed, scale=None):
    """Deterministic uniform init (PyTorch's default kaiming-uniform bounds) from our generator,
    so a golden depends only on (config, shape, seed)."""
    g = _gen(seed, 99)
    for name, p in m.named_parameters():
        if name.startswith("bn"):
            continue
        fan_in = p[0].numel() if p.dim() > 1 else max(1, p.numel())
        bound = scale if scale is not None else 1.0 / fan_in ** 0.5
        p.data.copy_((torch.rand(p.shape, generator=g) * 2 - 1) * bound)


def _bad(key, why):
    raise SystemExit(f"make_golden: config key '{key}': {why}")


def _check_act(cfg):
    if cfg.get("act") not in ("none", "relu"):
        _bad("act", f"must be 'none' or 'relu', got {cfg.get('act')!r}")


def _check_conv(cfg, cin, transposed):
    _check_act(cfg)
    g = cfg["groups"]
    if not isinstance(g, int) or g < 1 or cin % g or cfg["cout"] % g:
        _bad("groups", f"{g!r} must divide the input channels ({cin}) and cout ({cfg['cout']})")
    if transposed:
        op, st, dil = _pair(cfg["output_padding"]), _pair(cfg["stride"]), _pair(cfg["dilation"])
        if any(o >= s and o >= d for o, s, d in zip(op, st, dil)):
            _bad("output_padding", f"{cfg['output_padding']!r} must be smaller than stride or dilation")


# ---- linear ----
def run_linear(cfg, shape, seed):
    _check_act(cfg)
    m = torch.nn.Linear(shape[-1], cfg["out"], bias=cfg["bias"]).eval()
    _init_params(m, seed)
    x = _randn(shape, seed, 1)
    y = m(x)
    if cfg["act"] == "relu":
        y = torch.relu(y)
    w = {"fc." + k: v for k, v in _weights(m).items()}
    return w, {"x": x}, {"y": y}


# ---- conv / deconv (+BN +act +residual) ----
def _conv_module(cfg, cin, transposed):
    kw = dict(stride=tuple(_pair(cfg["stride"])), padding=tuple(_pair(cfg["padding"])),
              dilation=tuple(_pair(cfg["dilation"])), groups=cfg["groups"], bias=cfg["bias"], bn=cfg["bn"],
              bn_eps=cfg["bn_eps"], act=cfg["act"], transposed=transposed)
    if transposed:
        kw["output_padding"] = tuple(_pair(cfg["output_padding"]))
    return B.ConvBNAct(cin, cfg["cout"], tuple(_pair(cfg["kernel"])), **kw).eval()


def run_conv2d(cfg, shape, seed):
    _check_conv(cfg, shape[1], False)
    m = _conv_module(cfg, shape[1], False)
    _init_params(m, seed)
    B.randomize_bn(m, _gen(seed, 2))
    x = _randn(shape, seed, 1)
    inputs = {"x": x}
    y0 = m.conv(x)
    res = None
    if cfg["residual"]:
        res = _randn(y0.shape, seed, 3)
        inputs["residual"] = res
    return _weights(m), inputs, {"y": m(x, res)}


def run_conv_transpose2d(cfg, shape, seed):
    _check_conv(cfg, shape[1], True)
    m = _conv_module(cfg, shape[1], True)
    _init_params(m, seed)
    B.randomize_bn(m, _gen(seed, 2))
    x = _randn(shape, seed, 1)
    return _weights(m), {"x": x}, {"y": m(x)}


# ---- parameter-free layers ----
def run_maxpool2d(cfg, shape, seed):
    if 2 * cfg["padding"] > cfg["kernel"]:
        _bad("padding", f"{cfg['padding']} must be at most half the kernel size {cfg['kernel']}")
    m = torch.nn.MaxPool2d(cfg["kernel"], cfg["stride"] or None, cfg["padding"], cfg["dilation"],
                           ceil_mode=cfg["ceil_mode"])
    x = _randn(shape, seed, 1)
    return {}, {"x": x}, {"y": m(x)}


def run_adaptive_avgpool2d(cfg, shape, seed):
    x = _randn(shape, seed, 1)
    return {}, {"x": x}, {"y": torch.nn.AdaptiveAvgPool2d(tuple(_pair(cfg["output_size"])))(x)}


def run_relu(cfg, shape, seed):
    x = _randn(shape, seed, 1)
    return {}, {"x": x}, {"y": torch.relu(x)}


def run_add(cfg, shape, seed):
    _check_act(cfg)
    a, b = _randn(shape, seed, 1), _randn(shape, seed, 2)
    y = a + b
    if cfg["act"] == "relu":
        y = torch.relu(y)
    return {}, {"x": a, "b": b}, {"y": y}


def run_concat(cfg, shape, seed):
    """Inputs x (shape) and x1.. with the channel counts in cfg["channels"], concatenated on dim 1."""
    xs = [_randn(shape, seed, 1)]
    for i, c in enumerate(cfg["channels"]):
        s = list(shape)
        s[1] = c
        xs.append(_randn(s, seed, 2 + i))
    inputs = {"x": xs[0]}
    inputs.update({f"x{i + 1}": t for i, t in enumerate(xs[1:])})
    return {}, inputs, {"y": torch.cat(xs, dim=1)}


def _resize_args(cfg):
    size = cfg["size"]
    sf = cfg["scale_factor"]
    if (size is None) == (sf is None):
        raise SystemExit("make_golden: upsample needs exactly one of size / scale_factor")
    return (tuple(_pair(size)) if size is not None else None), (tuple(_pair(sf)) if sf is not None else None)


def run_upsample_nearest(cfg, shape, seed):
    size, sf = _resize_args(cfg)
    x = _randn(shape, seed, 1)
    return {}, {"x": x}, {"y": B.upsample(x, "nearest", size, sf)}


def run_upsample_bilinear(cfg, shape, seed):
    size, sf = _resize_args(cfg)
    x = _randn(shape, seed, 1)
    return {}, {"x": x}, {"y": B.upsample(x, "bilinear", size, sf, cfg["align_corners"])}


# ---- ResNet blocks and networks ----
def _block_graph(block_cls, cfg, shape, seed):
    from torchvision.models.resnet import BasicBlock  # noqa: F401 (block_cls is one of these)
    planes, stride = cfg["planes"], cfg["stride"]
    if not cfg["downsample"] and (stride != 1 or shape[1] != planes * block_cls.expansion):
        raise SystemExit(f"make_golden: a block without downsample needs stride 1 and input channels "
                         f"= planes * {block_cls.expansion} (got C={shape[1]}, planes {planes}, stride {stride})")
    norm = lambda c: torch.nn.BatchNorm2d(c, eps=cfg["bn_eps"])  # noqa: E731
    down = None
    if cfg["downsample"]:
        down = torch.nn.Sequential(torch.nn.Conv2d(shape[1], planes * block_cls.expansion, 1, stride, bias=False),
                                   norm(planes * block_cls.expansion))
    m = block_cls(shape[1], planes, stride, down, norm_layer=norm).eval()
    _init_params(m, seed)
    B.randomize_bn(m, _gen(seed, 2))
    x = _randn(shape, seed, 1)
    return _weights(m), {"x": x}, {"y": m(x)}


def run_basicblock(cfg, shape, seed):
    from torchvision.models.resnet import BasicBlock
    return _block_graph(BasicBlock, cfg, shape, seed)


def run_bottleneck(cfg, shape, seed):
    from torchvision.models.resnet import Bottleneck
    return _block_graph(Bottleneck, cfg, shape, seed)


def run_resnet(cfg, shape, seed):
    if cfg["depth"] not in (18, 34, 50, 101, 152):
        _bad("depth", f"must be 18, 34, 50, 101 or 152, got {cfg['depth']!r}")
    if not 1 <= cfg["num_stages"] <= 4:
        _bad("num_stages", f"must be 1..4, got {cfg['num_stages']!r}")
    m = ResNet(cfg["depth"], cfg["base_width"], shape[1], cfg["bn_eps"], cfg["num_stages"], cfg["maxpool"],
               cfg["stem_channels"]).eval()
    g = _gen(seed, 98)
    for name, p in m.named_parameters():  # kaiming-normal (fan_out) like torchvision, from our generator
        if p.dim() == 4:
            fan_out = p.shape[0] * p.shape[2] * p.shape[3]
            p.data.copy_(torch.randn(p.shape, generator=g) * (2.0 / fan_out) ** 0.5)
    B.randomize_bn(m, _gen(seed, 2))
    # Keep activations O(1) through 100+ residual adds: shrink each block's last BN scale
    # (the role of torchvision's zero_init_residual, without making the branch vanish).
    for mod in m.modules():
        last = getattr(mod, "bn3", None) if hasattr(mod, "conv3") else getattr(mod, "bn2", None)
        if hasattr(mod, "downsample") and last is not None:
            last.weight.data.mul_(0.3)
    x = _randn(shape, seed, 1)
    outs = m(x)
    return _weights(m), {"x": x}, {f"c{i + 2}": o for i, o in enumerate(outs)}


CONV = {"cout": 8, "kernel": 3, "stride": 1, "padding": 1, "dilation": 1, "groups": 1, "bias": True, "bn": False,
        "bn_eps": 1e-5, "act": "none", "residual": False}
DECONV = {"cout": 8, "kernel": 2, "stride": 2, "padding": 0, "output_padding": 0, "dilation": 1, "groups": 1,
          "bias": True, "bn": False, "bn_eps": 1e-5, "act": "none"}
BLOCK = {"planes": 8, "stride": 1, "downsample": False, "bn_eps": 1e-5}
RESNET = {"depth": 18, "base_width": 8, "bn_eps": 1e-5, "num_stages": 4, "maxpool": True, "stem_channels": 0}

# Tolerances. Exact ops (pool max, relu, concat, nearest) must match bit for bit (atol 0). Sums
# of products differ from PyTorch only in order (GEMM blocking, Winograd for 3x3 s1 convs, BN
# folded into the weights), ~1e-6 relative per layer; ResNets accumulate that over 18..101
# layers, so their bound is looser.
EXACT = {"atol": 0.0, "rtol": 0.0, "nmse": 0.0}
SUMS = {"atol": 1e-4, "rtol": 1e-4, "nmse": 1e-9}
INTERP = {"atol": 1e-6, "rtol": 1e-5, "nmse": 1e-12}
DEEP = {"atol": 2e-4, "rtol": 2e-4, "nmse": 1e-9}

GRAPHS = {
    "layers_linear": Graph(defaults={"out": 16, "bias": True, "act": "none"}, run=run_linear, tolerance=SUMS,
                           input_shape="2,3,17", doc="nn.Linear(in = last input dim, out) [+ReLU]; weights fc.*"),
    "layers_conv2d": Graph(defaults=CONV, run=run_conv2d, tolerance=SUMS, input_shape="1,4,9,11",
                           doc="Conv2d [+BatchNorm2d(bn_eps)] [+in/residual] [+ReLU]; weights conv.*, bn.*"),
    "layers_conv_transpose2d": Graph(defaults=DECONV, run=run_conv_transpose2d, tolerance=SUMS, input_shape="1,4,5,7",
                                     doc="ConvTranspose2d [+BatchNorm2d(bn_eps)] [+ReLU]; weights conv.*, bn.*"),
    "layers_maxpool2d": Graph(defaults={"kernel": 3, "stride": 2, "padding": 1, "dilation": 1, "ceil_mode": False},
                              run=run_maxpool2d, tolerance=EXACT, input_shape="2,3,11,13",
                              doc="MaxPool2d (stride 0 = kernel)"),
    "layers_adaptive_avgpool2d": Graph(defaults={"output_size": 1}, run=run_adaptive_avgpool2d,
                                       tolerance={"atol": 1e-6, "rtol": 1e-5, "nmse": 1e-12}, input_shape="2,5,7,9",
                                       doc="AdaptiveAvgPool2d(output_size: int or [h, w])"),
    "layers_relu": Graph(defaults={}, run=run_relu, tolerance=EXACT, input_shape="2,3,5,7", doc="ReLU"),
    "layers_add": Graph(defaults={"act": "none"}, run=run_add, tolerance=EXACT, input_shape="2,3,5,7",
                        doc="in/x + in/b [+ReLU]"),
    "layers_concat": Graph(defaults={"channels": [5, 1]}, run=run_concat, tolerance=EXACT, input_shape="2,3,5,7",
                           doc="cat([in/x, in/x1, ...], dim=1); channels: those of x1.."),
    "layers_upsample_nearest": Graph(defaults={"size": None, "scale_factor": 2}, run=run_upsample_nearest,
                                     tolerance=EXACT, input_shape="1,3,5,7",
                                     doc="F.interpolate nearest; exactly one of size ([h, w] or int) / scale_factor"),
    "layers_upsample_bilinear": Graph(defaults={"size": None, "scale_factor": 2, "align_corners": False},
                                      run=run_upsample_bilinear, tolerance=INTERP, input_shape="1,3,5,7",
                                      doc="F.interpolate bilinear; exactly one of size / scale_factor"),
    "layers_basicblock": Graph(defaults=BLOCK, run=run_basicblock, tolerance=SUMS, input_shape="1,8,9,9",
                               doc="torchvision BasicBlock(in = input C, planes, stride, downsample)"),
    "layers_bottleneck": Graph(defaults=dict(BLOCK, planes=2), run=run_bottleneck, tolerance=SUMS, input_shape="1,8,9,9",
                               doc="torchvision Bottleneck(in = input C, planes, stride, downsample)"),
    "layers_resnet": Graph(defaults=RESNET, run=run_resnet, tolerance=DEEP, input_shape="1,3,64,64",
                           doc="ResNet C2..C5 (torchvision names; base_width scales every stage)"),
}
