#include "layers/conv.h"

#include <cmath>

namespace p3d {

void load_bn_affine(WeightStore& ws, const std::string& p, int64_t c, float eps, Tensor& scale, Tensor& shift) {
    Tensor g = ws.get(p + ".weight", {c}), b = ws.get(p + ".bias", {c});
    Tensor m = ws.get(p + ".running_mean", {c}), v = ws.get(p + ".running_var", {c});
    ws.skip(p + ".num_batches_tracked");
    scale = Tensor::empty({c});
    shift = Tensor::empty({c});
    for (int64_t i = 0; i < c; ++i) {
        // float32 like PyTorch's eval BatchNorm: (x - m) / sqrt(v + eps) * g + b
        float s = g.data()[i] / std::sqrt(v.data()[i] + eps);
        scale.data()[i] = s;
        shift.data()[i] = b.data()[i] - m.data()[i] * s;
    }
}

void Conv2d::load(WeightStore& ws, const std::string& prefix, const Conv2dGeom& geom, bool has_bias,
                  const BnSpec& bn, Act a) {
    P3D_CHECK(geom.cin > 0 && geom.cout > 0 && geom.groups > 0 && geom.cin % geom.groups == 0 &&
                  geom.cout % geom.groups == 0,
              prefix, ": bad conv geometry");
    g = geom;
    act = a;
    Tensor wt = ws.get(prefix + ".weight", {g.cout, g.cin / g.groups, g.kh, g.kw});
    bias = Tensor::zeros({g.cout});
    if (has_bias) bias.copy_from(ws.get(prefix + ".bias", {g.cout}));
    if (!bn.prefix.empty()) {
        Tensor scale, shift;
        load_bn_affine(ws, bn.prefix, g.cout, bn.eps, scale, shift);
        const int64_t per = wt.numel() / g.cout;
        for (int64_t o = 0; o < g.cout; ++o) {
            for (int64_t k = 0; k < per; ++k) wt.data()[o * per + k] *= scale.data()[o];
            bias.data()[o] = bias.data()[o] * scale.data()[o] + shift.data()[o];
        }
    }
    w = conv2d_pack(g, wt.data(), KernelIsa::best, WinoMode::auto_, ws.wino_weights);
}

Tensor Conv2d::forward(const Tensor& x, Ctx& ctx, const Tensor* residual) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(1) == g.cin, "conv expects [N, ", g.cin, ", H, W], got ", x.shape().to_string());
    Conv2dShape s{g, (int)x.dim(0), (int)x.dim(2), (int)x.dim(3)};
    P3D_CHECK(s.oh() > 0 && s.ow() > 0, "conv input ", x.shape().to_string(), " too small for the kernel");
    Tensor y = ctx.arena.alloc({x.dim(0), g.cout, s.oh(), s.ow()});
    if (residual) P3D_CHECK(residual->shape() == y.shape(), "residual ", residual->shape().to_string(), " vs output ", y.shape().to_string());
    conv2d_nchw_f32(s, x.data(), w, bias.data(), residual ? residual->data() : nullptr, act, y.data(), ctx.arena,
                    ctx.exact);
    return y;
}

}  // namespace p3d
