#include "layers/conv_transpose.h"

namespace p3d {

void ConvTranspose2d::load(WeightStore& ws, const std::string& prefix, const ConvT2dGeom& geom, bool has_bias,
                           const BnSpec& bn, Act a) {
    P3D_CHECK(geom.cin > 0 && geom.cout > 0 && geom.groups > 0 && geom.cin % geom.groups == 0 &&
                  geom.cout % geom.groups == 0 && geom.kh > 0 && geom.kw > 0 && geom.sh > 0 && geom.sw > 0 &&
                  geom.dh > 0 && geom.dw > 0 && geom.ph >= 0 && geom.pw >= 0 && geom.oph >= 0 && geom.opw >= 0,
              prefix, ": bad conv-transpose geometry");
    // PyTorch's rule: output_padding must be smaller than either stride or dilation.
    P3D_CHECK((geom.oph < geom.sh || geom.oph < geom.dh) && (geom.opw < geom.sw || geom.opw < geom.dw), prefix,
              ": output_padding must be smaller than stride or dilation");
    g = geom;
    act = a;
    const int cout_g = g.cout / g.groups;
    Tensor wt = ws.get(prefix + ".weight", {g.cin, cout_g, g.kh, g.kw});
    bias = Tensor::zeros({g.cout});
    if (has_bias) bias.copy_from(ws.get(prefix + ".bias", {g.cout}));
    if (!bn.prefix.empty()) {
        Tensor scale, shift;
        load_bn_affine(ws, bn.prefix, g.cout, bn.eps, scale, shift);
        const int cin_g = g.cin / g.groups, kk = g.kh * g.kw;
        for (int ci = 0; ci < g.cin; ++ci)
            for (int col = 0; col < cout_g; ++col) {
                const float sc = scale.data()[(ci / cin_g) * cout_g + col];
                float* p = wt.data() + ((int64_t)ci * cout_g + col) * kk;
                for (int k = 0; k < kk; ++k) p[k] *= sc;
            }
        for (int o = 0; o < g.cout; ++o) bias.data()[o] = bias.data()[o] * scale.data()[o] + shift.data()[o];
    }
    w = conv_transpose2d_pack(g, wt.data());
}

Tensor ConvTranspose2d::forward(const Tensor& x, Ctx& ctx) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(1) == g.cin, "conv-transpose expects [N, ", g.cin, ", H, W], got ",
              x.shape().to_string());
    ConvT2dShape s{g, (int)x.dim(0), (int)x.dim(2), (int)x.dim(3)};
    P3D_CHECK(s.h > 0 && s.w > 0 && s.oh() > 0 && s.ow() > 0, "conv-transpose input ", x.shape().to_string(),
              " gives an empty output");
    Tensor y = ctx.arena.alloc({x.dim(0), g.cout, s.oh(), s.ow()});
    conv_transpose2d_nchw_f32(s, x.data(), w, bias.data(), act, y.data(), ctx.arena);
    return y;
}

}  // namespace p3d
