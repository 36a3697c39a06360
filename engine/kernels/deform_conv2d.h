#pragma once
// Deformable convolution v1 (mmcv DeformConv2d / torchvision.ops.deform_conv2d without mask),
// NCHW float32, deform_groups = 1, any groups / stride / padding / dilation, no bias:
//   y[n,co,oh,ow] = sum_{ci in group(co), i, j} w[co, ci, i, j] *
//                   bilerp0(x[n, ci], oh*sh - ph + i*dh + off[n, 2k, oh, ow],
//                                     ow*sw - pw + j*dw + off[n, 2k+1, oh, ow]),   k = i*kw + j
// bilerp0(p, y, x): 0 if y <= -1 || y >= H || x <= -1 || x >= W; else the bilinear mix of the 4
// neighbours, each neighbour outside the map contributing 0 (mmcv's deformable_im2col_bilinear).
#include <cstdint>

#include "engine/arena.h"

namespace p3d {

struct DeformConv2dShape {
    int n = 1, cin = 0, cout = 0, h = 0, w = 0;
    int kh = 3, kw = 3, sh = 1, sw = 1, ph = 1, pw = 1, dh = 1, dw = 1, groups = 1;
    int oh() const { return (h + 2 * ph - dh * (kh - 1) - 1) / sh + 1; }
    int ow() const { return (w + 2 * pw - dw * (kw - 1) - 1) / sw + 1; }
};

// x [n, cin, h, w], offset [n, 2*kh*kw, oh, ow], w [cout, cin/groups, kh, kw] -> y [n, cout, oh, ow].
// Fast path: per tile of output pixels, the 4 neighbour indices and weights of every (tap, pixel)
// are computed once and shared by all input channels (deform_groups = 1), the bilinear im2col
// columns are gathered into per-thread scratch (from `scratch`, taken before the parallel region)
// and multiplied by the group's weight rows with a register-tiled kernel. Parallel over
// (n, pixel tile); every output element has one fixed summation order -> thread-count invariant.
void deform_conv2d_nchw_f32(const DeformConv2dShape& s, const float* x, const float* offset, const float* w,
                            float* y, Arena& scratch);
// The same kernel instantiated on the scalar Vec type (tests run it in every build).
void deform_conv2d_nchw_f32_scalar(const DeformConv2dShape& s, const float* x, const float* offset,
                                   const float* w, float* y, Arena& scratch);

// Naive twin (test oracle): the formula above, one output at a time.
void deform_conv2d_nchw_f32_ref(const DeformConv2dShape& s, const float* x, const float* offset, const float* w,
                                float* y);

}  // namespace p3d
