#pragma once
// fp16 FMA convolution, NCHW implicit GEMM with the weights on the left (P3D_HAVE_GEMM_F16 only,
// i.e. P3D_ARCH=armv8.2; docs/arm.md "fp16 FMA"):
//   y[n,co,p] = act(float_sum + bias[co] + res[n,co,p]),  float_sum = sum_c float(H_c[co,p]),
//   H_c[co,p] = sum_{k in chunk c} w16[co,k] x16[k,p]   (fp16 FMA, one rounding per k step)
// k = (ci, i, j) over the receptive field (cin/groups x kh x kw, in that order), p = output pixel;
// x16 = the input tap rounded to fp16 (FCVT, nearest even; 0 outside the image), w16 = the weight as
// gemm_pack_b_f16 stores it (nearest even, fp16 subnormals as zero). Chunks of kGemmF16Chunk
// consecutive k from k = 0, added into fp32 in increasing k: gemm_f16_packed's arithmetic with A and
// B swapped (gemm_f16_tile.h's register tile, A = the weight panel, B = the im2col panel in fp16).
#include <cstdint>

#include "engine/arena.h"
#include "engine/kernels/conv2d_types.h"
#include "engine/kernels/gemm_f16_neon.h"

#ifdef P3D_HAVE_GEMM_F16
namespace p3d {

struct PackedConvH {
    Conv2dGeom g;
    int64_t K = 0;  // cin/groups * kh * kw
    Tensor panels;  // [groups][ceil(cout_g/8)][K][8] fp16 bit patterns (rows past cout_g: zero)
    bool defined() const { return K > 0; }
};
// w [cout, cin/groups, kh, kw] packed once (load time).
PackedConvH conv2d_pack_h(const Conv2dGeom& g, const float* w);

// x [n, cin, h, w] -> y [n, cout, oh, ow]; bias [cout] or null, residual (y's shape) or null;
// y must not alias x or residual. Per-thread B panels come from `scratch` (no heap allocation);
// any thread count gives the same bits.
void conv2d_nchw_f16(const Conv2dShape& s, const float* x, const PackedConvH& w, const float* bias,
                     const float* residual, Act act, float* y, Arena& scratch);

// Naive twin from the unpacked weights w [cout, cin/groups, kh, kw]: scalar fp16 FMADD and FCVT in
// the same order, element by element.
void conv2d_nchw_f16_plain(const Conv2dShape& s, const float* x, const float* w, const float* bias,
                           const float* residual, Act act, float* y, int chunk = kGemmF16Chunk);

}  // namespace p3d
#endif
