#!/usr/bin/python3
"""PyTorch side of bench_attention: the same cases with the reference modules of
reference/p3d_ref/attention.py (MSDeformAttn on the grid_sample path, nn.MultiheadAttention), the
same shapes and thread count. Prints one JSON line {case: median ms}.

  bench_attention_torch.py --threads T [--reps R] [--cases msda_enc,msda_enc_core,msda_dec,mha]"""
import argparse
import json
import math
import os
import sys
import time


import torch

from p3d_ref.attention import MSDeformAttn, ms_deform_attn_core_pytorch

LEVELS = [(108, 192), (54, 96), (27, 48), (14, 24)]


def median_ms(fn, warmup, reps):
    for _ in range(warmup):
        fn()
    t = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        t.append((time.perf_counter() - t0) * 1e3)
    t.sort()
    return t[len(t) // 2]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, required=True)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--cases", default="msda_enc,msda_enc_core,msda_dec,mha")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    cases = a.cases.split(",")
    d, M, L, P = 256, 8, 4, 4
    ss = torch.tensor(LEVELS, dtype=torch.int64)
    n = sum(h * w for h, w in LEVELS)
    start = torch.tensor([0] + [h * w for h, w in LEVELS][:-1]).cumsum(0)
    m = MSDeformAttn(d, L, M, P).eval()
    src = torch.randn(1, n, d)
    # encoder reference points: pixel centres of every level (no padding)
    refs = []
    for h, w in LEVELS:
        yy, xx = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
        refs.append(torch.stack([xx.flatten() / w, yy.flatten() / h], -1))
    ref = torch.cat(refs)[None, :, None, :].expand(1, n, L, 2).contiguous()
    out = {}
    with torch.no_grad():
        if "msda_enc" in cases:
            out["msda_enc"] = median_ms(lambda: m(src, ref, src, ss, start), 0, a.reps)
        if "msda_enc_core" in cases:
            value = torch.randn(1, n, M, d // M)
            loc = (ref[:, :, None, :, None, :] + torch.randn(1, n, M, L, P, 2) * 0.01).contiguous()
            aw = torch.softmax(torch.randn(1, n, M, L * P), -1).view(1, n, M, L, P)
            out["msda_enc_core"] = median_ms(lambda: ms_deform_attn_core_pytorch(value, ss, loc, aw), 0, a.reps)
        if "msda_dec" in cases:
            q = torch.randn(1, 900, d)
            box = torch.cat([torch.rand(1, 900, 1, 2), torch.rand(1, 900, 1, 2) * 0.3 + 0.02], -1).expand(1, 900, L, 4)
            box = box.contiguous()
            out["msda_dec"] = median_ms(lambda: m(q, box, src, ss, start), 1, a.reps)
        if "mha" in cases:
            mha = torch.nn.MultiheadAttention(d, M).eval()
            tgt, pos = torch.randn(900, 1, d), torch.randn(900, 1, d)
            def run():
                qk = tgt + pos
                return mha(qk, qk.clone(), tgt, need_weights=False)
            out["mha"] = median_ms(run, 2, a.reps * 3)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
