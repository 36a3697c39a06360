#!/usr/bin/python3
"""Why Winograd convs stay fp32 under --precision bf16 (docs/precision.md): the error of one 3x3
conv computed as Winograd F(4x4, 3x3) / F(6x6, 3x3) with the transformed weights U = G g G^T and
inputs V = B^T d B rounded to bf16 (what a bf16 tile GEMM would multiply), against bf16 direct
(weights and inputs rounded, the engine's bf16 path) and fp32 Winograd. Toom-Cook matrices with the
engine's points (F(4x4): 0, +-1, +-2; F(6x6): 0, +-1, +-2, +-1/2; engine/kernels/winograd.cpp).
NMSE against a float64 direct conv of the unrounded operands; N(0,1) inputs, He-scaled weights.
  PYTHONPATH=reference python3 bench/wino_bf16_error.py [--cin 256] [--tiles 16] [--seed 0]"""
import argparse

import numpy as np
import numpy.polynomial.polynomial as npoly
import torch


def bf16(x):
    return x.to(torch.bfloat16).to(torch.float32)


def toom_cook(m):
    """A^T [m, n], G [n, 3], B^T [n, n] of F(m x m, 3x3), n = m + 2 (last point at infinity)."""
    pts = [0.0, 1.0, -1.0, 2.0, -2.0] + ([0.5, -0.5] if m == 6 else [])
    n = m + 2
    p = np.array(pts)
    at = np.zeros((m, n))
    for i in range(m):
        at[i, :n - 1] = p ** i
    at[m - 1, n - 1] = 1
    g = np.zeros((n, 3))
    for j, q in enumerate(pts):
        den = np.prod([q - r for r in pts if r != q])
        g[j] = [q ** k / den for k in range(3)]
    g[n - 1] = [0, 0, 1]
    bt = np.zeros((n, n))
    for j, q in enumerate(pts):
        bt[j, :n - 1] = npoly.polyfromroots([r for r in pts if r != q])
    bt[n - 1] = npoly.polyfromroots(pts)
    return [torch.tensor(a, dtype=torch.float32) for a in (at, g, bt)]


def winograd(x, w, m, round_uv):
    at, g, bt = toom_cook(m)
    n = m + 2
    u = torch.einsum("ij,ocjk,lk->ocil", g, w, g)
    th, tw = (x.shape[1] - 2) // m, (x.shape[2] - 2) // m
    d = torch.stack([torch.stack([x[:, i * m:i * m + n, j * m:j * m + n] for j in range(tw)], 1) for i in range(th)], 1)
    v = torch.einsum("ij,ctsjk,lk->ctsil", bt, d, bt)
    if round_uv:
        u, v = bf16(u), bf16(v)
    y = torch.einsum("ij,otsjk,lk->otsil", at, torch.einsum("ocil,ctsil->otsil", u, v), at)
    return y.permute(0, 1, 3, 2, 4).reshape(w.shape[0], th * m, tw * m)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cin", type=int, default=256)
    ap.add_argument("--tiles", type=int, default=16, help="output tiles of 6x6 per side (4x4 tiles cover the same area)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    torch.manual_seed(a.seed)
    side = 6 * a.tiles
    x = torch.randn(a.cin, side + 2, side + 2)
    w = torch.randn(a.cin, a.cin, 3, 3) / (9 * a.cin) ** 0.5
    ref = torch.nn.functional.conv2d(x.double()[None], w.double())[0]

    def nmse(y):
        r = ref[:, :y.shape[1], :y.shape[2]].float()
        return float(((y - r) ** 2).mean() / (r ** 2).mean())

    print(f"3x3 conv {a.cin}->{a.cin} on {side}x{side}, NMSE vs float64 direct")
    print("  bf16 direct (the engine's bf16 path)     %.2e" % nmse(torch.nn.functional.conv2d(bf16(x)[None].double(), bf16(w).double())[0].float()))
    for m in (4, 6):
        print(f"  F({m}x{m}) fp32                            %.2e" % nmse(winograd(x, w, m, False)))
        print(f"  F({m}x{m}) with U and V rounded to bf16     %.2e" % nmse(winograd(x, w, m, True)))


if __name__ == "__main__":
    main()
