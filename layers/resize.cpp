#include "layers/resize.h"

#include <cmath>

#include "engine/kernels/resize.h"

namespace p3d {

std::pair<int, int> Upsample::out_size(int h, int w) const {
    if (out_h > 0 || out_w > 0) return {out_h, out_w};
    const double oh = std::floor((double)h * scale_h), ow = std::floor((double)w * scale_w);
    P3D_CHECK(oh < 2147483647.0 && ow < 2147483647.0, "upsample: output size overflows");
    return {(int)oh, (int)ow};
}

Tensor Upsample::forward(const Tensor& x, Ctx& ctx) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(2) > 0 && x.dim(3) > 0, "upsample expects [N, C, H>0, W>0], got ", x.shape().to_string());
    const bool by_size = out_h > 0 || out_w > 0;
    P3D_CHECK(by_size ? (out_h > 0 && out_w > 0) : (scale_h > 0 && scale_w > 0),
              "upsample: give an output size or positive scale factors");
    const int h = (int)x.dim(2), w = (int)x.dim(3);
    auto [oh, ow] = out_size(h, w);
    P3D_CHECK(oh > 0 && ow > 0, "upsample of ", x.shape().to_string(), " gives an empty output");
    Tensor y = ctx.arena.alloc({x.dim(0), x.dim(1), oh, ow});
    // ATen passes the user's scale factor to the kernel (not out/in) when one was given.
    const bool ac = mode == UpsampleMode::bilinear && align_corners;
    const float rh = resize_scale(h, oh, ac, by_size ? 0.0 : scale_h);
    const float rw = resize_scale(w, ow, ac, by_size ? 0.0 : scale_w);
    const int64_t planes = x.dim(0) * x.dim(1);
    if (mode == UpsampleMode::nearest)
        upsample_nearest_nchw_f32(planes, h, w, oh, ow, rh, rw, x.data(), y.data());
    else
        upsample_bilinear_nchw_f32(planes, h, w, oh, ow, rh, rw, ac, x.data(), y.data());
    return y;
}

}  // namespace p3d
