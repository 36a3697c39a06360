#pragma once
// Upsampling of NCHW float32 planes with PyTorch's F.interpolate index rules (ATen UpSample.h).
//   `scale` arguments are ATen's per-dim ratio: 1/scale_factor when the caller gave a
//   scale_factor, else in/out (nearest, bilinear align_corners=false); (in-1)/(out-1) for
//   align_corners=true. resize_scale() computes it.
//   nearest:  y[oh, ow] = x[min(floor(oh*rh), H-1), min(floor(ow*rw), W-1)]  (float products;
//             out == in copies, out == 2 in uses dst/2, like ATen's nearest_idx)
//   bilinear: src = align_corners ? r*dst : max(r*(dst+0.5)-0.5, 0); i0 = floor(src),
//             i1 = min(i0+1, in-1), l1 = src - i0;
//             y = (x00*lw0 + x01*lw1)*lh0 + (x10*lw0 + x11*lw1)*lh1    (ATen's order)
#include <cstdint>

namespace p3d {

// ATen's ratio for one dim. scale_factor <= 0 means "not given" (size was given).
float resize_scale(int64_t in, int64_t out, bool align_corners, double scale_factor);

// x [planes, H, W] -> y [planes, OH, OW]; threaded over output rows.
void upsample_nearest_nchw_f32(int64_t planes, int h, int w, int oh, int ow, float rh, float rw, const float* x, float* y);
void upsample_bilinear_nchw_f32(int64_t planes, int h, int w, int oh, int ow, float rh, float rw, bool align_corners,
                                const float* x, float* y);

// Naive twins (test oracles): per-pixel index computation, no hoisting.
void upsample_nearest_nchw_f32_ref(int64_t planes, int h, int w, int oh, int ow, float rh, float rw, const float* x, float* y);
void upsample_bilinear_nchw_f32_ref(int64_t planes, int h, int w, int oh, int ow, float rh, float rw, bool align_corners,
                                    const float* x, float* y);

}  // namespace p3d
