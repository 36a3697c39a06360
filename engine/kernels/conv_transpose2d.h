#pragma once
// 2-D transposed convolution (nn.ConvTranspose2d), NCHW, float32, fused bias + activation:
//   y[n,co,oh,ow] = act( bias[co] + sum_{ci in group(co), i, j : oh = ih*sh - ph + i*dh, ow = iw*sw - pw + j*dw}
//                        x[n,ci,ih,iw] * w[ci, co % cout_g, i, j] )
// Output size: OH = (H-1)*sh - 2ph + dh*(kh-1) + oph + 1 (same for W). Weights [cin, cout/groups, kh, kw].
//
// Fast path: per (image, group) one GEMM cols[cout_g*kh*kw, H*W] = Wt[cout_g*kh*kw, cin_g] x X[cin_g, H*W]
// (weights transposed once at pack), then col2im threaded over output channels (each output
// element summed by one thread in a fixed tap order). kernel == stride with no padding/dilation
// (SECONDFPN's deconvs) has no overlapping taps: col2im is a plain scatter.
#include <cstdint>

#include "engine/arena.h"
#include "engine/kernels/act.h"
#include "engine/tensor.h"

namespace p3d {

struct ConvT2dGeom {
    int cin = 0, cout = 0, kh = 1, kw = 1, sh = 1, sw = 1, ph = 0, pw = 0, oph = 0, opw = 0, dh = 1, dw = 1, groups = 1;
};
struct ConvT2dShape {
    ConvT2dGeom g;
    int n = 1, h = 0, w = 0;
    int oh() const { return (h - 1) * g.sh - 2 * g.ph + g.dh * (g.kh - 1) + g.oph + 1; }
    int ow() const { return (w - 1) * g.sw - 2 * g.pw + g.dw * (g.kw - 1) + g.opw + 1; }
};

struct PackedConvT {
    ConvT2dGeom g;
    Tensor w;   // [cin, cout/groups, kh, kw] (as given; the naive path and tests use it)
    Tensor wt;  // [groups, cout_g*kh*kw, cin_g]: the GEMM's A operand
};
PackedConvT conv_transpose2d_pack(const ConvT2dGeom& g, const float* w);

// Whether the geometry takes the scatter-only col2im (kernel == stride, no padding, dilation 1).
bool conv_transpose2d_is_k_eq_s(const ConvT2dGeom& g);

// scratch: the cols buffer (cout*kh*kw*H*W floats) is taken from it for the call.
void conv_transpose2d_nchw_f32(const ConvT2dShape& s, const float* x, const PackedConvT& w, const float* bias, Act act,
                               float* y, Arena& scratch);

// Naive twin (test oracle): gathers each output from the definition above, w [cin, cout/groups, kh, kw].
void conv_transpose2d_nchw_f32_ref(const ConvT2dShape& s, const float* x, const float* w, const float* bias, Act act,
                                   float* y);

}  // namespace p3d
