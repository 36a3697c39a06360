#include "layers/deconv_ks.h"

#include "engine/check.h"
#include "engine/kernels/channel_ops.h"

namespace p3d {

void DeconvKS::load(WeightStore& ws, const std::string& prefix, int ci, int co, int st, const BnSpec& bn) {
    cin = ci, cout = co, s = st;
    Tensor wt = ws.get(prefix + ".weight", {cin, cout, s, s});  // ConvTranspose2d layout [in, out, k, k]
    Tensor scale, shift;
    load_bn_affine(ws, bn.prefix, cout, bn.eps, scale, shift);
    const int rows = cout * s * s;
    Tensor w1 = Tensor::empty({rows, cin, 1, 1});
    bias = Tensor::empty({rows});
    for (int c = 0; c < cout; ++c)
        for (int ij = 0; ij < s * s; ++ij) {
            const int r = c * s * s + ij;
            for (int i = 0; i < cin; ++i)
                w1.data()[(int64_t)r * cin + i] = wt.data()[((int64_t)i * cout + c) * s * s + ij] * scale.data()[c];
            bias.data()[r] = shift.data()[c];
        }
    Conv2dGeom g;
    g.cin = cin, g.cout = rows;
    w = conv2d_pack(g, w1.data());
}

void DeconvKS::forward_into(const Tensor& x, Tensor& y, int c0, Ctx& ctx) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(1) == cin, "deconv expects [N, ", cin, ", H, W], got ", x.shape().to_string());
    const int n = (int)x.dim(0), h = (int)x.dim(2), wd = (int)x.dim(3);
    P3D_CHECK(y.ndim() == 4 && y.dim(0) == n && y.dim(2) == (int64_t)h * s && y.dim(3) == (int64_t)wd * s &&
                  c0 + cout <= y.dim(1),
              "deconv output ", y.shape().to_string(), " does not fit level of ", x.shape().to_string());
    Conv2dShape cs{w.g, n, h, wd};
    Tensor t = ctx.arena.alloc({(int64_t)n, (int64_t)cout * s * s, (int64_t)h, (int64_t)wd});
    conv2d_nchw_f32(cs, x.data(), w, bias.data(), nullptr, Act::relu, t.data(), ctx.arena, ctx.exact);
    if (s == 1) {
        for (int b = 0; b < n; ++b)
            std::memcpy(y.data() + ((int64_t)b * y.dim(1) + c0) * h * wd, t.data() + (int64_t)b * cout * h * wd,
                        sizeof(float) * cout * h * wd);
    } else {
        pixel_shuffle_into_nchw_f32(t.data(), n, cout, s, h, wd, y.data(), (int)y.dim(1), c0);
    }
}

}  // namespace p3d
