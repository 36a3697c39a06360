"""Golden graphs of the attention area (layers/{norm,activations,attention,deform_attn,pos_embed}.h).

Input shapes: attention_layernorm / _softmax / _act: the shape of x; attention_groupnorm: N,C,H,W;
attention_mha / attention_sam: B,Lq,Lk; attention_sine: B,H,W; attention_query_sine: Q,B,R (R = 2
or 4); attention_fourier: B,K (K points per batch); attention_msda: B,Lq. Masks are bool (stored
as int64 0/1, True = masked/padding) unless the config says "additive". Weights are seeded random;
everything depends only on (config, input shape, seed)."""
import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from p3d_ref import attention as A
from p3d_ref.graphs import Graph


def _gen(seed, k):
    return torch.Generator().manual_seed(seed * 1000 + 17 + k)


def _randn(shape, seed, k, scale=1.0):
    return torch.randn(*shape, generator=_gen(seed, k)) * scale


def _rand(shape, seed, k, lo=0.0, hi=1.0):
    return torch.rand(*shape, generator=_gen(seed, k)) * (hi - lo) + lo


def _init(m, seed, k=50, scale=1.0):
    """Uniform +-scale/sqrt(fan_in) on every parameter (PyTorch's default bound), seeded."""
    for i, (name, p) in enumerate(sorted(m.named_parameters())):
        fan_in = p.shape[-1] if p.dim() > 1 else max(1, p.numel())
        bound = scale / math.sqrt(fan_in)
        p.data.copy_(_rand(p.shape, seed, k + i, -bound, bound))


def _sd(m, prefix):
    return {prefix + k: v.detach().clone() for k, v in m.state_dict().items()}


def _need(shape, n, graph):
    if len(shape) != n:
        raise SystemExit(f"make_golden: graph '{graph}' needs an input shape of {n} dims, got {shape}")


# ---------------------------------------------------------------- norms, softmax, activations

def run_layernorm(cfg, shape, seed):
    d = shape[-1]
    m = nn.LayerNorm(d, eps=cfg["eps"], elementwise_affine=cfg["affine"])
    if cfg["affine"]:
        m.weight.data.copy_(_randn([d], seed, 1, 0.5) + 1)
        m.bias.data.copy_(_randn([d], seed, 2, 0.5))
    # a large common offset checks the two-pass variance
    x = _randn(shape, seed, 3) * 2 + cfg["offset"]
    ins = {"x": x}
    z = x
    if cfg["residual"]:
        r = _randn(shape, seed, 4)
        ins["residual"] = r
        z = x + r
    return (_sd(m, "norm.") if cfg["affine"] else {}), ins, {"y": m(z)}


def run_groupnorm(cfg, shape, seed):
    c = shape[1]
    m = nn.GroupNorm(cfg["groups"], c, eps=cfg["eps"], affine=cfg["affine"])
    if cfg["affine"]:
        m.weight.data.copy_(_randn([c], seed, 1, 0.5) + 1)
        m.bias.data.copy_(_randn([c], seed, 2, 0.5))
    x = _randn(shape, seed, 3) * 3 + 1.5
    return (_sd(m, "norm.") if cfg["affine"] else {}), {"x": x}, {"y": m(x)}


def _bool_mask(shape, seed, k, p):
    return _rand(shape, seed, k) < p


def run_softmax(cfg, shape, seed):
    x = _randn(shape, seed, 1, cfg["scale"])
    ins = {"x": x}
    z = x
    if cfg["mask"] != "none":
        ms = shape[len(shape) - cfg["mask_dims"]:]
        if cfg["mask"] == "boolean":
            b = _bool_mask(ms, seed, 2, 0.4)
            b[..., 0] = False  # keep one entry per row (a fully masked row is NaN in PyTorch)
            ins["mask"] = b
            z = x.masked_fill(b, float("-inf"))
        else:
            a = _randn(ms, seed, 2, 2.0)
            a = a.masked_fill(_bool_mask(ms, seed, 3, 0.3), float("-inf"))
            a[..., 0] = 0.5
            ins["mask"] = a
            z = x + a
    return {}, ins, {"y": F.softmax(z, dim=-1)}


def run_act(cfg, shape, seed):
    x = _randn(shape, seed, 1, 3.0)
    if cfg["act"] == "relu":
        y = F.relu(x)
    elif cfg["act"] == "gelu":
        y = F.gelu(x)
    else:
        raise SystemExit(f"make_golden: attention_act: act must be relu or gelu, got {cfg['act']!r}")
    return {}, {"x": x}, {"y": y}


# ---------------------------------------------------------------- attention

def _key_padding(b, lk, seed, k):
    """True = padding; batch element i pads its last (i * 3) % lk keys, never key 0."""
    m = torch.zeros(b, lk, dtype=torch.bool)
    for i in range(b):
        n = min((i * 3 + (seed % 2)) % lk, lk - 1)
        if n:
            m[i, lk - n:] = True
    return m


def run_mha(cfg, shape, seed):
    _need(shape, 3, "attention_mha")
    b, lq, lk = shape
    d, heads = cfg["d"], cfg["heads"]
    m = nn.MultiheadAttention(d, heads, batch_first=cfg["batch_first"])
    m.eval()
    _init(m, seed)
    bf = cfg["batch_first"]
    if cfg["self_attn"]:
        if lq != lk:
            raise SystemExit("make_golden: attention_mha self_attn needs Lq == Lk")
        tgt, pos = _randn([b, lq, d], seed, 1), _randn([b, lq, d], seed, 2)
        ins = {"tgt": tgt if bf else tgt.transpose(0, 1).contiguous(),
               "pos": pos if bf else pos.transpose(0, 1).contiguous()}
        q = k = ins["tgt"] + ins["pos"]
        v = ins["tgt"].clone()
        k = k.clone()  # distinct tensors: keeps nn.MultiheadAttention off its fast path
    else:
        def mk(n, kk):
            t = _randn([b, n, d], seed, kk)
            return t if bf else t.transpose(0, 1).contiguous()
        ins = {"query": mk(lq, 1), "key": mk(lk, 2), "value": mk(lk, 3)}
        q, k, v = ins["query"], ins["key"], ins["value"]
    kpm = None
    if cfg["key_padding"]:
        kpm = _key_padding(b, lk, seed, 4)
        ins["key_padding_mask"] = kpm
    am = None
    if cfg["attn_mask"] == "boolean":
        am = _bool_mask([lq, lk], seed, 5, 0.3)
        am[:, 0] = False
        ins["attn_mask"] = am
    elif cfg["attn_mask"] == "additive":
        am = _randn([lq, lk], seed, 5).masked_fill(_bool_mask([lq, lk], seed, 6, 0.3), float("-inf"))
        am[:, 0] = 0.0
        ins["attn_mask"] = am
    out, _ = m(q, k, v, key_padding_mask=kpm, attn_mask=am, need_weights=False)
    return _sd(m, "attn."), ins, {"out": out}


def run_sam(cfg, shape, seed):
    _need(shape, 3, "attention_sam")
    b, lq, lk = shape
    d = cfg["d"]
    m = A.SamAttention(d, cfg["heads"], cfg["downsample_rate"])
    _init(m, seed)
    ins = {"q": _randn([b, lq, d], seed, 1), "k": _randn([b, lk, d], seed, 2), "v": _randn([b, lk, d], seed, 3)}
    kpm = None
    if cfg["key_padding"]:
        kpm = _key_padding(b, lk, seed, 4)
        ins["key_padding_mask"] = kpm
    out = m(ins["q"], ins["k"], ins["v"], key_padding_mask=kpm)
    return _sd(m, "attn."), ins, {"out": out}


# ---------------------------------------------------------------- positional encodings

def _image_mask(b, h, w, seed):
    """DETR batching: image i keeps a top-left valid block, the rest is padding (image 0 unpadded)."""
    m = torch.ones(b, h, w, dtype=torch.bool)
    g = _gen(seed, 40)
    for i in range(b):
        vh = h if i == 0 else int(torch.randint(1, h + 1, (1,), generator=g))
        vw = w if i == 0 else int(torch.randint(1, w + 1, (1,), generator=g))
        m[i, :vh, :vw] = False
    return m


def run_sine(cfg, shape, seed):
    _need(shape, 3, "attention_sine")
    b, h, w = shape
    if cfg["num_feats"] < 2 or cfg["num_feats"] % 2:
        raise SystemExit("make_golden: attention_sine: num_feats must be even (sin/cos pairs)")
    mask = _image_mask(b, h, w, seed) if cfg["use_mask"] else torch.zeros(b, h, w, dtype=torch.bool)
    if cfg["variant"] == "dino":
        pe = A.PositionEmbeddingSineHW(cfg["num_feats"], 20, 20, normalize=True)
    elif cfg["variant"] == "deformable":
        pe = A.PositionEmbeddingSine(cfg["num_feats"], 10000, normalize=True)
    else:
        raise SystemExit(f"make_golden: attention_sine: variant must be dino or deformable, got {cfg['variant']!r}")
    return {}, {"mask": mask}, {"pos": pe(mask)}


def run_query_sine(cfg, shape, seed):
    _need(shape, 3, "attention_query_sine")
    if shape[2] not in (2, 4):
        raise SystemExit("make_golden: attention_query_sine: last dim must be 2 or 4")
    pos = _rand(shape, seed, 1)
    return {}, {"pos": pos}, {"qse": A.gen_sineembed_for_position(pos)}


def run_fourier(cfg, shape, seed):
    _need(shape, 2, "attention_fourier")
    b, k = shape
    pe = A.PositionEmbeddingRandom(cfg["feats"])
    pe.positional_encoding_gaussian_matrix.copy_(_randn([2, cfg["feats"]], seed, 1))
    ih, iw = cfg["img_h"], cfg["img_w"]
    coords = torch.stack([_rand([b, k], seed, 2, -0.1 * iw, 1.1 * iw), _rand([b, k], seed, 3, -0.1 * ih, 1.1 * ih)], -1)
    x0, y0 = _rand([b], seed, 4, 0, iw * 0.7), _rand([b], seed, 5, 0, ih * 0.7)
    boxes = torch.stack([x0, y0, x0 + _rand([b], seed, 6, 1, iw * 0.3), y0 + _rand([b], seed, 7, 1, ih * 0.3)], -1)
    corners = (boxes + 0.5).reshape(-1, 2, 2)  # SAM _embed_boxes: pixel centres, (B, 2, 2)
    outs = {"points": pe.forward_with_coords(coords, (ih, iw)),
            "boxes": pe.forward_with_coords(corners, (ih, iw)),
            "dense": pe((cfg["dense_h"], cfg["dense_w"]))[None]}
    return _sd(pe, "pe."), {"coords": coords, "boxes": boxes}, outs


# ---------------------------------------------------------------- MSDeformAttn

_BORDER_OFFSETS = [-0.5, -0.25, 0.0, 0.25, 0.5, -3.0, 3.0, -0.75, 1.0]


def run_msda(cfg, shape, seed):
    _need(shape, 2, "attention_msda")
    b, lq = shape
    d, heads, points, levels = cfg["d"], cfg["heads"], cfg["points"], cfg["levels"]
    nl = len(levels)
    ss = torch.tensor(levels, dtype=torch.int64).reshape(nl, 2)
    hw = [int(h) * int(w) for h, w in levels]
    n = sum(hw)
    start = torch.tensor([0] + hw[:-1]).cumsum(0)
    m = A.MSDeformAttn(d, nl, heads, points)
    _init(m, seed)
    with torch.no_grad():
        if cfg["offsets"] == "border":
            # offsets = bias exactly; refs on 0 / 1 / centre put samples exactly on h_im = -1, 0,
            # H-1, H, between and outside (h_im = ref*H + off - 0.5)
            m.sampling_offsets.weight.zero_()
            idx = torch.randint(0, len(_BORDER_OFFSETS), m.sampling_offsets.bias.shape, generator=_gen(seed, 10))
            m.sampling_offsets.bias.copy_(torch.tensor(_BORDER_OFFSETS)[idx])
        else:
            # spread of a few pixels, like trained offsets
            m.sampling_offsets.weight.mul_(4.0)
            m.sampling_offsets.bias.copy_(_randn(m.sampling_offsets.bias.shape, seed, 11, 2.0))
        m.attention_weights.weight.mul_(3.0)
    q = _randn([b, lq, d], seed, 1)
    x = _randn([b, n, d], seed, 2)
    if cfg["ref_dim"] == 2:
        if cfg["offsets"] == "border":
            choice = torch.tensor([0.0, 1.0, 0.5, 0.0, 1.0])
            ref = choice[torch.randint(0, 5, (b, lq, nl, 2), generator=_gen(seed, 12))]
            ref = torch.where(_rand([b, lq, nl, 2], seed, 13) < 0.2, _rand([b, lq, nl, 2], seed, 14, -0.2, 1.2), ref)
        else:
            ref = _rand([b, lq, nl, 2], seed, 3, -0.1, 1.1)
    elif cfg["ref_dim"] == 4:
        ref = torch.cat([_rand([b, lq, nl, 2], seed, 3, -0.05, 1.05), _rand([b, lq, nl, 2], seed, 4, 0.02, 0.8)], -1)
    else:
        raise SystemExit("make_golden: attention_msda: ref_dim must be 2 or 4")
    ins = {"query": q, "ref": ref, "input": x, "spatial_shapes": ss}
    mask = None
    if cfg["padding"]:
        mask = torch.zeros(b, n, dtype=torch.bool)
        g = _gen(seed, 20)
        for i in range(1, b):
            for l, (h, w) in enumerate(levels):
                vh, vw = int(torch.randint(1, h + 1, (1,), generator=g)), int(torch.randint(1, w + 1, (1,), generator=g))
                lm = torch.ones(h, w, dtype=torch.bool)
                lm[:vh, :vw] = False
                mask[i, int(start[l]):int(start[l]) + h * w] = lm.flatten()
        ins["padding_mask"] = mask
    taps = {}
    out = m(q, ref, x, ss, start, mask, taps=taps)
    return _sd(m, "attn."), ins, {"out": out, "core": taps["core"]}


GRAPHS = {
    "attention_layernorm": Graph(defaults={"eps": 1e-5, "affine": True, "residual": False, "offset": 0.0},
                                 run=run_layernorm, input_shape="2,5,37",
                                 doc="nn.LayerNorm over the last dim (optionally of x + residual)"),
    "attention_groupnorm": Graph(defaults={"groups": 4, "eps": 1e-5, "affine": True}, run=run_groupnorm,
                                 input_shape="2,16,5,7", doc="nn.GroupNorm on N,C,*"),
    "attention_softmax": Graph(defaults={"mask": "none", "mask_dims": 1, "scale": 4.0}, run=run_softmax,
                               input_shape="3,4,17",
                               doc="softmax over the last dim; mask none|additive|boolean over the last mask_dims dims"),
    "attention_act": Graph(defaults={"act": "gelu"}, run=run_act, input_shape="3,41", doc="relu | gelu (erf)"),
    "attention_mha": Graph(defaults={"d": 32, "heads": 4, "batch_first": False, "self_attn": False,
                                     "key_padding": False, "attn_mask": "none"},
                           run=run_mha, input_shape="2,9,13",
                           doc="nn.MultiheadAttention; attn_mask none|additive|boolean; self_attn: q=k=tgt+pos, v=tgt"),
    "attention_sam": Graph(defaults={"d": 32, "heads": 4, "downsample_rate": 2, "key_padding": False},
                           run=run_sam, input_shape="2,5,19", doc="SAM transformer.Attention (+ key padding)"),
    "attention_sine": Graph(defaults={"variant": "dino", "num_feats": 128, "use_mask": True}, run=run_sine,
                            input_shape="2,6,9", doc="sine positional encoding from a padding mask"),
    "attention_query_sine": Graph(defaults={}, run=run_query_sine, input_shape="7,2,4",
                                  doc="DINO gen_sineembed_for_position"),
    "attention_fourier": Graph(defaults={"feats": 16, "img_h": 864, "img_w": 1536, "dense_h": 5, "dense_w": 7},
                               run=run_fourier, input_shape="2,5",
                               doc="SAM PositionEmbeddingRandom: points, box corners (+0.5), dense grid"),
    "attention_msda": Graph(defaults={"d": 64, "heads": 2, "points": 3, "levels": [[17, 23], [9, 12], [3, 1], [1, 1]],
                                      "ref_dim": 2, "padding": False, "offsets": "random", "layout": "batch_first"},
                            run=run_msda, input_shape="2,11",
                            tolerance={"atol": 2e-4, "rtol": 1e-4, "nmse": 1e-8},
                            doc="MSDeformAttn (grid_sample core); offsets random|border; layout of the C++ call"),
}
