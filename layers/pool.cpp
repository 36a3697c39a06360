#include "layers/pool.h"

namespace p3d {

MaxPool2d MaxPool2d::make(int k, int stride, int pad, int dil, bool ceil) {
    MaxPool2d m;
    m.kh = m.kw = k;
    m.sh = m.sw = stride > 0 ? stride : k;
    m.ph = m.pw = pad;
    m.dh = m.dw = dil;
    m.ceil_mode = ceil;
    m.validate();
    return m;
}

void MaxPool2d::validate() const {
    P3D_CHECK(kh >= 1 && kw >= 1 && sh >= 1 && sw >= 1 && dh >= 1 && dw >= 1, "maxpool: kernel, stride and dilation must be >= 1");
    P3D_CHECK(ph >= 0 && pw >= 0 && 2 * ph <= kh && 2 * pw <= kw, "maxpool: padding must be at most half the kernel size");
}

Tensor MaxPool2d::forward(const Tensor& x, Ctx& ctx) const {
    P3D_CHECK(x.ndim() == 4, "maxpool expects [N, C, H, W], got ", x.shape().to_string());
    validate();
    Pool2dShape s{(int)x.dim(0), (int)x.dim(1), (int)x.dim(2), (int)x.dim(3), kh, kw, sh, sw, ph, pw, dh, dw, ceil_mode};
    P3D_CHECK(s.oh() > 0 && s.ow() > 0, "maxpool input ", x.shape().to_string(), " too small for the kernel");
    Tensor y = ctx.arena.alloc({x.dim(0), x.dim(1), s.oh(), s.ow()});
    maxpool2d_nchw_f32(s, x.data(), y.data());
    return y;
}

Tensor AdaptiveAvgPool2d::forward(const Tensor& x, Ctx& ctx) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(2) > 0 && x.dim(3) > 0, "adaptive avgpool expects [N, C, H>0, W>0], got ", x.shape().to_string());
    P3D_CHECK(oh >= 1 && ow >= 1, "adaptive avgpool: output size must be >= 1");
    Tensor y = ctx.arena.alloc({x.dim(0), x.dim(1), oh, ow});
    adaptive_avgpool2d_nchw_f32(x.dim(0) * x.dim(1), (int)x.dim(2), (int)x.dim(3), oh, ow, x.data(), y.data());
    return y;
}

}  // namespace p3d
