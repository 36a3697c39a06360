#include "layers/deform_conv.h"

#include "engine/check.h"
#include "engine/kernels/deform_conv2d.h"

namespace p3d {

void DeformConv2d::load(WeightStore& ws, const std::string& p, int c_, int groups_) {
    c = c_, groups = groups_;
    P3D_CHECK(groups > 0 && c % groups == 0, p, ": DCN channels ", c, " not divisible by groups ", groups);
    weight = ws.get(p + ".weight", {c, c / groups, 3, 3});
    Conv2dGeom g;
    g.cin = c, g.cout = 18, g.kh = g.kw = 3, g.ph = g.pw = 1;
    offset.load(ws, p + ".conv_offset", g, true);
}

Tensor DeformConv2d::forward(const Tensor& x, Ctx& ctx) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(1) == c, "DCN expects [N, ", c, ", H, W], got ", x.shape().to_string());
    Tensor off = offset.forward(x, ctx);  // [N, 18, H, W]: (dy, dx) per tap
    Tensor y = ctx.arena.alloc(x.shape());
    DeformConv2dShape s;
    s.n = (int)x.dim(0), s.cin = c, s.cout = c, s.h = (int)x.dim(2), s.w = (int)x.dim(3), s.groups = groups;
    deform_conv2d_nchw_f32(s, x.data(), off.data(), weight.data(), y.data(), ctx.arena);
    return y;
}

}  // namespace p3d
