#!/usr/bin/python3
"""PyTorch side of bench_dino: builds DINO (reference/p3d_ref/dino.py) with random weights
(dino.random_init(seed)), writes them as an engine weights file (graph "dino"), writes the input
image tensor, times the reference per stage on the same input, counts FLOPs per stage, and prints
one JSON line: {"stages": {name: {"ms": median, "gflop": ...}}, "total_ms": ..., "threads": N}.

  bench_dino_ref.py --weights W.safetensors --input X.safetensors [--config JSON] [--h 864] [--w 1536]
                    [--threads 2] [--reps 2] [--seed 0] [--no-time] [--no-flops]

--config {"backbone": "vit"} is the ViT-S/16 DINO (p3d_ref/vit.py defaults); --no-time --no-flops
only writes the files (no reference forward at all: FLOPs reported as 0).

Stages (as the engine's profiler names them): backbone (ResNet body), neck (input_proj + sine PE),
encoder, query_select (flatten + proposals + enc heads + top-k), decoder, post_process.
FLOPs = 2 x MACs of convs, linears, MHA (4 Q d^2 + 2 Q^2 d) and the deformable sampling
(Lq M L P Dh x 5), the ViT's attention (2 x 2 N^2 D: QK^T and AV; its qkv / proj are Linears),
ConvTranspose2d (input numel x cout x k^2); the reference's enc bbox MLP runs on all N tokens (the engine: Q), counted as run."""
import argparse
import json
import os
import statistics
import sys
import time


import torch
import torch.nn as nn

from p3d_ref import dino as D
from p3d_ref import dino_transformer as DT
from p3d_ref import st
from p3d_ref import vit as V


def stage_of(name):
    if name.startswith("backbone"):
        return "backbone"
    if name.startswith("input_proj"):
        return "neck"
    if name.startswith("transformer.encoder"):
        return "encoder"
    if name.startswith("transformer.decoder") or name.startswith("bbox_embed") or name.startswith("class_embed"):
        return "decoder"
    return "query_select"


def flop_hooks(model, flops):
    """Forward hooks adding each module's FLOPs to flops[stage]; returns the handles."""
    hooks = []
    for name, m in model.named_modules():
        s = stage_of(name)
        if isinstance(m, nn.Conv2d):
            hooks.append(m.register_forward_hook(lambda mod, i, o, s=s: flops.__setitem__(
                s, flops[s] + 2.0 * o.numel() * mod.in_channels // mod.groups * mod.kernel_size[0] * mod.kernel_size[1])))
        elif isinstance(m, nn.Linear):
            hooks.append(m.register_forward_hook(lambda mod, i, o, s=s: flops.__setitem__(
                s, flops[s] + 2.0 * o.numel() * mod.in_features)))
        elif isinstance(m, nn.ConvTranspose2d):
            hooks.append(m.register_forward_hook(lambda mod, i, o, s=s: flops.__setitem__(
                s, flops[s] + 2.0 * i[0].numel() * mod.out_channels // mod.groups * mod.kernel_size[0] * mod.kernel_size[1])))
        elif isinstance(m, V.Attention):
            hooks.append(m.register_forward_hook(lambda mod, i, o, s=s: flops.__setitem__(
                s, flops[s] + 2.0 * 2 * i[0].shape[1] ** 2 * i[0].shape[2])))
        elif isinstance(m, nn.MultiheadAttention):
            hooks.append(m.register_forward_hook(lambda mod, i, o, s=s: flops.__setitem__(
                s, flops[s] + 2.0 * (4 * i[0].shape[0] * mod.embed_dim ** 2 + 2 * i[0].shape[0] ** 2 * mod.embed_dim))))
        elif isinstance(m, DT.MSDeformAttn):
            hooks.append(m.register_forward_hook(lambda mod, i, o, s=s: flops.__setitem__(
                s, flops[s] + 2.0 * i[0].shape[1] * mod.n_heads * mod.n_levels * mod.n_points
                * (mod.d_model // mod.n_heads) * 5)))
    return hooks


def timed_forward(model, x):
    """DINO.forward with a clock at every stage boundary (same modules, same order)."""
    t = {}
    T = model.transformer
    c0 = time.perf_counter()
    mask = torch.zeros(x.shape[0], x.shape[2], x.shape[3], dtype=torch.bool)
    feats = model.backbone[0](x, mask)
    c1 = time.perf_counter()
    poss = [model.backbone[1](m).to(f.dtype) for f, m in feats]
    srcs = [model.input_proj[l](f) for l, (f, m) in enumerate(feats)]
    masks = [m for f, m in feats]
    for l in range(len(srcs), model.num_feature_levels):
        src = model.input_proj[l](feats[-1][0] if l == len(feats) else srcs[-1])
        m = torch.nn.functional.interpolate(mask[None].float(), size=src.shape[-2:]).to(torch.bool)[0]
        srcs.append(src)
        masks.append(m)
        poss.append(model.backbone[1](m).to(src.dtype))
    c2 = time.perf_counter()
    # transformer: encoder / decoder timed by hooks, the rest is query selection
    marks = {}
    h1 = T.encoder.register_forward_pre_hook(lambda *a: marks.__setitem__("e0", time.perf_counter()))
    h2 = T.encoder.register_forward_hook(lambda *a: marks.__setitem__("e1", time.perf_counter()))
    h3 = T.decoder.register_forward_pre_hook(lambda *a: marks.__setitem__("d0", time.perf_counter()))
    h4 = T.decoder.register_forward_hook(lambda *a: marks.__setitem__("d1", time.perf_counter()))
    hs, reference = T(srcs, masks, poss)
    for h in (h1, h2, h3, h4):
        h.remove()
    # heads of the last layer only (what inference needs)
    logits = model.class_embed[-1](hs[-1])
    boxes = (model.bbox_embed[-1](hs[-1]) + DT.inverse_sigmoid(reference[-2])).sigmoid()
    c3 = time.perf_counter()
    D.post_process(logits, boxes, torch.tensor([[x.shape[2], x.shape[3]]]), model.cfg["num_select"])
    c4 = time.perf_counter()
    t["backbone"] = c1 - c0
    t["neck"] = c2 - c1
    t["encoder"] = marks["e1"] - marks["e0"]
    t["decoder"] = (marks["d1"] - marks["d0"]) + (c3 - marks["d1"])
    t["query_select"] = (c3 - c2) - t["encoder"] - t["decoder"]
    t["post_process"] = c4 - c3
    return {k: v * 1e3 for k, v in t.items()}


def build(cfg, seed, h, w):
    """The bench's DINO (config cfg over dino.DEFAULT_CONFIG, weights dino.random_init(seed), eval
    mode) and its input image [1, 3, h, w] (normal, seed + 1). Also used by bench/compare/dino_export.py."""
    model = D.DINO(cfg).eval()
    D.random_init(model, seed)
    x = torch.randn(1, 3, h, w, generator=torch.Generator().manual_seed(seed + 1))
    return model, x


def write(model, x, weights, image):
    """The engine weights file (graph "dino", the state dict verbatim) and the input tensor file ("image")."""
    st.save(weights, {k: v.contiguous() for k, v in model.state_dict().items()},
            {"graph": "dino", "config": json.dumps(model.cfg, sort_keys=True)})
    st.save(image, {"image": x})


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", required=True)
    ap.add_argument("--input", required=True)
    ap.add_argument("--config", default="{}")
    ap.add_argument("--h", type=int, default=864)
    ap.add_argument("--w", type=int, default=1536)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--no-time", action="store_true", help="only write the files and count FLOPs")
    ap.add_argument("--no-flops", action="store_true", help="with --no-time: no reference forward at all")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    model, x = build(json.loads(a.config), a.seed, a.h, a.w)
    write(model, x, a.weights, a.input)
    # FLOPs are counted by hooks during the first run (warm-up, or the first timed run: the hooks
    # cost microseconds against seconds of compute), so a slow machine pays for no extra forward.
    flops = {k: 0.0 for k in ["backbone", "neck", "encoder", "query_select", "decoder", "post_process"]}
    hooks = flop_hooks(model, flops)
    total = None
    runs = []
    with torch.no_grad():
        for i in range(0 if a.no_time and a.no_flops else a.warmup + (0 if a.no_time else a.reps)):
            r = timed_forward(model, x)
            if i == 0:
                for h in hooks:
                    h.remove()
            if i >= a.warmup:
                runs.append(r)
        if not runs and a.no_time and a.warmup == 0 and not a.no_flops:
            timed_forward(model, x)
            for h in hooks:
                h.remove()
    stages = {k: {"gflop": v / 1e9} for k, v in flops.items()}
    if runs:
        for k in stages:
            stages[k]["ms"] = statistics.median(r[k] for r in runs)
        total = statistics.median(sum(r.values()) for r in runs)
    print(json.dumps({"stages": stages, "total_ms": total, "threads": a.threads, "torch": torch.__version__}))


if __name__ == "__main__":
    main()
