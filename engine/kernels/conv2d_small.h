#pragma once
// Direct convolution for very few output channels (CenterHead output convs: 3x3, cin 64 -> cout
// 1..3 at 256x256), where the implicit-GEMM path wastes most of its 14-row tile and pays im2col:
//   y[n,co,oh,ow] = act( acc + bias[co] + residual[n,co,oh,ow] ),
//   acc = sum_{k in increasing order} w[co,k] * x[n, ci, oh - ph + ki*dh, ow - pw + kj*dw],
//   k = (ci*kh + ki)*kw + kj  (stride 1, groups 1, zero padding).
// Vectorised over output columns; all cout x (column vectors) accumulators stay in registers.
// Same operation order as conv2d_implicit_gemm_f32 (fma over k from 0, then + bias, + residual,
// act), so the result is bit-identical to it, for any thread count.
#include "engine/kernels/conv2d_types.h"

namespace p3d {

// Largest cout the kernel is compiled for (conv2d_small_cout_f32 asserts cout <= this).
inline constexpr int kConv2dSmallCoutMax = 8;
// Largest cout for which conv2d_small_cout_applies says yes. Measured (bench_conv_small, AVX-512,
// 3x3 cin 64 at 256x256, 2 threads): still ~4.6x faster than the implicit GEMM at cout 8.
inline constexpr int kConv2dSmallCoutThreshold = 8;

// groups 1, stride 1, cout <= kConv2dSmallCoutThreshold; any kernel size, padding, dilation.
bool conv2d_small_cout_applies(const Conv2dGeom& g);

// x [n, cin, h, w], y and residual [n, cout, oh, ow], bias [cout] (bias, residual may be null).
// w: conv2d_pack output (uses w.packed, laid out for w.isa). No heap allocation, no scratch.
void conv2d_small_cout_f32(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                           const float* residual, Act act, float* y);

}  // namespace p3d
