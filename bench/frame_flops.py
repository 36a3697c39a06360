#!/usr/bin/python3
"""FLOPs of one whole Pro3D frame per stage, and the time floor they imply at a given FMA peak.

The frame is bench_frame's: DINO R50 4-scale at 864x1536 prompting Pro3D pro3d_r101 (R101,
6-channel stem, 256x256 BEV, single-conv BEV encoder, functionality heads) with K prompts.
Counted by forward hooks on the reference modules (random weights; FLOPs do not depend on them):
  direct:   2 x MACs of every Conv2d / ConvTranspose2d / Linear / DCN (sampling, softmax, norms,
            MSDA's bilinear taps not counted);
  executed: the same, but the stride-1 3x3 convs that the engine runs as Winograd counted at the
            multiplies of their tile GEMMs (F(6x6): 64 per 36 outputs, F(4x4): 36 per 16, per
            input x output channel; transforms not counted), with the engine's rules
            (engine/kernels/winograd.cpp: winograd_pays, winograd_choose_tile);
  bf16 run: the executed FLOPs under --precision bf16 (dilated 3x3s leave Winograd for the bf16
            direct GEMM) and, of those, the ones that run in bf16 (docs/precision.md: every
            Linear, and the Conv2ds off Winograd where conv2d_bf16_pays: 1x1s, kxk convs with >= 16
            input and >= 32 output channels per group, not small-cout; DCNs, the stems and
            transposed convs stay fp32).
Prints a table and, last, one JSON line. Floor = FLOPs / peak: no schedule of these FLOPs on a
machine with that FMA peak can take less time.

  PYTHONPATH=reference python3 bench/frame_flops.py [--peak GFLOPS] [--prompts 10] [--threads 2]
"""
import argparse
import importlib.util
import json
import math
import os

import torch
from torch import nn

from p3d_ref import bev_model as bm
from p3d_ref import dino as D
from p3d_ref import pro3d_model as pm

HERE = os.path.dirname(os.path.abspath(__file__))

STAGES_2D = [("transformer.encoder", "2d.encoder"), ("transformer.decoder", "2d.decoder"),
             ("transformer.enc_", "2d.query_select"), ("backbone", "2d.backbone"),
             ("input_proj", "2d.neck"), ("", "2d.decoder")]  # bbox/class embeds, label_enc
STAGES_3D = [("backbone.img_backbone", "3d.image_backbone"), ("backbone.img_neck", "3d.image_neck"),
             ("backbone.height_net", "3d.height_net"), ("prompt_encoder", "3d.fusion"),
             ("fusion", "3d.fusion"), ("head.bev_encoder", "3d.bev_encoder"), ("head", "3d.heads")]


def stage_of(name, table):
    for prefix, stage in table:
        if name.startswith(prefix):
            return stage
    return table[-1][1]


def winograd_tile(m, out):
    """The engine's Winograd tile for this conv (0 = direct), as engine/kernels/winograd.cpp."""
    if not (isinstance(m, nn.Conv2d) and m.kernel_size == (3, 3) and m.stride == (1, 1) and m.groups == 1):
        return 0
    if m.dilation[0] != m.dilation[1] or m.in_channels < 32 or m.out_channels < 32:
        return 0
    oh, ow, d = out.shape[-2], out.shape[-1], m.dilation[0]
    tile = 6 if d == 1 and m.in_channels * m.out_channels <= 256 * 512 else 4
    th, tw = math.ceil(math.ceil(oh / d) / tile), math.ceil(math.ceil(ow / d) / tile)
    if oh * ow < 64 or 16 * oh * ow < 6 * d * d * th * tw * tile * tile:
        return 0
    return tile


def small_cout(m):
    """The engine's small-cout direct conv (engine/kernels/conv2d_small.cpp), fp32 in every precision."""
    return m.out_channels <= 8 and m.stride == (1, 1) and m.groups == 1


def bf16_pays(m):
    """engine/kernels/conv2d.cpp conv2d_bf16_pays: the convs that run bf16 when off Winograd."""
    if small_cout(m):
        return False
    if m.kernel_size == (1, 1):
        return True
    return m.in_channels // m.groups >= 16 and m.out_channels // m.groups >= 32


def flops(m, inp, out):
    """(direct, executed in fp32 runs, executed in bf16 runs, of which bf16) FLOPs of one module call."""
    if isinstance(m, bm.DCN):  # its conv_offset is a Conv2d child, counted on its own
        f = 2.0 * out.numel() * m.weight.shape[1] * 9
        return f, f, f, 0.0
    if isinstance(m, nn.Conv2d):
        direct = 2.0 * out.numel() * m.in_channels // m.groups * m.kernel_size[0] * m.kernel_size[1]
        tile = winograd_tile(m, out)
        b = direct if bf16_pays(m) else 0.0
        if not tile:
            return direct, direct, direct, b
        d = m.dilation[0]
        oh, ow = out.shape[-2], out.shape[-1]
        tiles = d * d * math.ceil(math.ceil(oh / d) / tile) * math.ceil(math.ceil(ow / d) / tile) * out.shape[0]
        n = tile + 2
        wino = 2.0 * tiles * n * n * m.in_channels * m.out_channels
        if d > 1:  # bf16 runs: the bf16 direct GEMM (conv2d_pack)
            return direct, wino, direct, b
        return direct, wino, wino, 0.0
    if isinstance(m, nn.ConvTranspose2d):
        f = 2.0 * inp[0].numel() * m.out_channels // m.groups * m.kernel_size[0] * m.kernel_size[1]
        return f, f, f, 0.0
    if isinstance(m, nn.Linear):
        f = 2.0 * out.numel() * m.in_features
        return f, f, f, f
    return 0.0, 0.0, 0.0, 0.0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--peak", type=float, default=0.0, help="FMA peak in GFLOP/s (fp32) for the floor column")
    ap.add_argument("--prompts", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    spec = importlib.util.spec_from_file_location("bench_frame_ref", os.path.join(HERE, "bench_frame_ref.py"))
    bfr = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bfr)

    cfg = pm.make_config({"preset": "pro3d_r101"})
    model = pm.randomize_(pm.Pro3D(cfg), a.seed).eval()
    dino = D.DINO(bfr.dino_config(cfg["prompt_classes"])).eval()
    D.random_init(dino, a.seed + 7)
    counts = {}

    def register(root, table):
        for name, mod in root.named_modules():
            if isinstance(mod, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear, bm.DCN)):
                stage = stage_of(name, table)

                def hook(m, i, o, stage=stage):
                    c = counts.setdefault(stage, [0.0, 0.0, 0.0, 0.0])
                    for j, f in enumerate(flops(m, i, o)):
                        c[j] += f

                mod.register_forward_hook(hook)

    register(dino, STAGES_2D)
    register(model, STAGES_3D)
    rng = torch.Generator().manual_seed(a.seed)
    H, W = cfg["final_h"], cfg["final_w"]
    with torch.no_grad():
        dino(torch.randn(1, 3, H, W, generator=rng))
        m, ida = bfr.mats(cfg)
        x = torch.randn(1, 3, H, W, generator=rng)
        xp = torch.randn(1, 3, H, W, generator=rng)
        k = a.prompts
        x0 = torch.rand(k, 1, generator=rng) * 1500
        y0 = torch.rand(k, 1, generator=rng) * 800 + 100
        boxes = torch.cat([x0, y0, x0 + 80, y0 + 60], 1)
        classes = torch.randint(0, len(cfg["prompt_classes"]), (k,), generator=rng)
        model(x, xp, m, pm.prompts_to_network(boxes, ida), classes)

    order = ["2d.backbone", "2d.neck", "2d.encoder", "2d.query_select", "2d.decoder", "3d.image_backbone",
             "3d.image_neck", "3d.fusion", "3d.height_net", "3d.bev_encoder", "3d.heads"]
    tot = [sum(c[j] for c in counts.values()) / 1e9 for j in range(4)]
    tot_d, tot_e, tot_eb, tot_b = tot
    print(f"{'stage':18s} {'direct GFLOP':>13s} {'executed fp32':>14s} {'executed bf16 run':>18s} {'of which bf16':>14s}")
    for s in order + sorted(set(counts) - set(order)):
        if s not in counts:
            continue
        print(f"{s:18s} " + " ".join(f"{v / 1e9:{w}.1f}" for v, w in zip(counts[s], (13, 14, 18, 14))))
    print(f"{'total':18s} " + " ".join(f"{v:{w}.1f}" for v, w in zip(tot, (13, 14, 18, 14))))
    out = {"stages": {s: {"direct_gflop": c[0] / 1e9, "executed_gflop": c[1] / 1e9, "executed_bf16_run_gflop": c[2] / 1e9,
                          "bf16_gflop": c[3] / 1e9} for s, c in counts.items()},
           "total_direct_gflop": tot_d, "total_executed_gflop": tot_e, "total_executed_bf16_run_gflop": tot_eb,
           "total_bf16_gflop": tot_b, "prompts": a.prompts}
    if a.peak:
        # bf16 floor: VDPBF16PS does two multiply-adds per fp32 lane, twice the fp32 FMA rate
        out.update(peak_gflops=a.peak, floor_ms_direct=1e3 * tot_d / a.peak, floor_ms_executed=1e3 * tot_e / a.peak,
                   floor_ms_bf16=1e3 * ((tot_eb - tot_b) / a.peak + tot_b / (2 * a.peak)))
        print(f"floor at {a.peak:.1f} GFLOP/s: direct {out['floor_ms_direct']:.0f} ms, executed "
              f"{out['floor_ms_executed']:.0f} ms, bf16 run {out['floor_ms_bf16']:.0f} ms")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
