#pragma once
// 2-D convolution, NCHW, float32, with a fused epilogue:
//   y[n,co,oh,ow] = act( bias[co] + residual[n,co,oh,ow]
//                        + sum_{ci in group(co), i, j} w[co, ci, i, j] * x[n, ci, oh*sh - ph + i*dh, ow*sw - pw + j*dw] )
// (zero padding; bias and residual optional). Weights are packed once (conv2d_pack) at load.
//
// Fast path (conv2d.cpp): implicit GEMM per (image, group): C[cout_g, oh*ow] = W[cout_g, K] x X,
// K = cin_g*kh*kw; W packed once into MR-row panels, X tiles packed on the fly (im2col of one
// K-block x column block, contiguous copies for 1x1) into per-thread arena scratch. Winograd
// F(6x6, 3x3) or F(4x4, 3x3) (winograd.cpp) for stride-1 3x3 convs where it pays, unless `exact`.
#include <cstdint>

#include "engine/arena.h"
#include "engine/kernels/act.h"
#include "engine/kernels/conv2d_types.h"
#include "engine/tensor.h"

namespace p3d {
// The original weights are not kept. `store` says which packed forms are built (pack_options.h).
// wino_tile: 4 or 6 forces the Winograd tile, 0 picks it by geometry (winograd_choose_tile).
// prec bf16: convs that may take Winograd keep fp32 (Winograd F(4x4) / F(6x6) does fewer
// multiplies than bf16's 2x), and so do small-cout convs (conv2d_small.h: a 14-row bf16 tile
// would be mostly padding; measured 4x slower on BEVHeight's head outputs); the others are packed
// as bf16 pairs (PackedConv::bf16). fp16 and
// fp32: fp32 panels (fp16 weight storage is for Linear only).
// Whether the bf16 path is faster than fp32 for this (non-Winograd) conv: 1x1s, and kxk convs with
// >= 16 input and >= 32 output channels per group (layers/precision.h conv_precision asks).
bool conv2d_bf16_pays(const Conv2dGeom& g);

PackedConv conv2d_pack(const Conv2dGeom& g, const float* w, KernelIsa isa = KernelIsa::best,
                       WinoMode wino = WinoMode::auto_, WinoWeights store = WinoWeights::both, int wino_tile = 0,
                       Precision prec = Precision::fp32);

// Fast path. `exact` forbids Winograd (direct summation order only).
void conv2d_nchw_f32(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                     const float* residual, Act act, float* y, Arena& scratch, bool exact);

// The implicit-GEMM path alone (no Winograd, no other special path): the reference order that the
// special direct paths reproduce bit-exactly (tests).
void conv2d_implicit_gemm_f32(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                              const float* residual, Act act, float* y, Arena& scratch);

// Whether y may alias the residual (y == residual): true when every output element's residual is
// read by the same thread right before that element is written, and nothing is stored to y
// earlier (Winograd's output transform; the implicit GEMM when K fits one K-block, so no partial
// sums are stored). Layers use it to write a residual block's sum over the dying shortcut tensor.
bool conv2d_residual_in_place_ok(const Conv2dShape& s, const PackedConv& w, bool exact);

// Whether conv2d_nchw_f32 would run this call with Winograd (shape-based choice).
bool conv2d_uses_winograd(const Conv2dShape& s, const PackedConv& w, bool exact);

// Naive twin of the bf16 path (test oracle): per output, bf16_dot2 over the k pairs of
// bf16(w) and bf16(x) (k = (ci*kh + i)*kw + j, zero padding read as +0), then + bias, + residual, act.
void conv2d_nchw_bf16_ref(const Conv2dShape& s, const float* x, const float* w, const float* bias,
                          const float* residual, Act act, float* y);

// Naive twin (test oracle), w in [cout, cin/groups, kh, kw].
void conv2d_nchw_f32_ref(const Conv2dShape& s, const float* x, const float* w, const float* bias,
                         const float* residual, Act act, float* y);

}  // namespace p3d
