#include "pro3d/models/bev/second_fpn.h"

#include <cmath>
#include <cstring>

#include "engine/parallel.h"

namespace p3d {


void SecondFpn::load(WeightStore& ws, const std::string& prefix, const std::vector<int>& in_channels,
                     const std::vector<double>& strides, int out_ch) {
    P3D_CHECK(in_channels.size() == strides.size() && !strides.empty(), prefix, ": levels mismatch");
    out = out_ch;
    levels.clear();
    levels.resize(strides.size());
    for (size_t i = 0; i < strides.size(); ++i) {
        Level& L = levels[i];
        const std::string p = prefix + ".deblocks." + std::to_string(i);
        const BnSpec bn{p + ".1", 1e-3f};
        L.up = strides[i] >= 1.0;
        if (L.up) {
            L.k = (int)std::lround(strides[i]);
            L.deconv.load(ws, p + ".0", in_channels[i], out, L.k, bn);
        } else {
            L.k = (int)std::lround(1.0 / strides[i]);
            Conv2dGeom g;
            g.cin = in_channels[i], g.cout = out, g.kh = g.kw = L.k, g.sh = g.sw = L.k;
            L.conv.load(ws, p + ".0", g, false, bn, Act::relu);
        }
    }
}

Tensor SecondFpn::alloc_output(const Tensor& x0, Ctx& ctx) const {
    P3D_CHECK(!levels.empty() && x0.ndim() == 4, "SECONDFPN: bad level-0 input ", x0.shape().to_string());
    const Level& L0 = levels[0];
    const int64_t H = L0.up ? x0.dim(2) * L0.k : x0.dim(2) / L0.k;
    const int64_t W = L0.up ? x0.dim(3) * L0.k : x0.dim(3) / L0.k;
    return ctx.arena.alloc({x0.dim(0), (int64_t)levels.size() * out, H, W});
}

void SecondFpn::forward_level(int i, const Tensor& xi, Tensor& y, Ctx& ctx) const {
    P3D_CHECK(i >= 0 && i < (int)levels.size(), "SECONDFPN has ", levels.size(), " levels, got level ", i);
    const Level& L = levels[i];
    const int64_t n = y.dim(0), H = y.dim(2), W = y.dim(3);
    P3D_CHECK(xi.ndim() == 4 && xi.dim(0) == n, "SECONDFPN level ", i, ": input ", xi.shape().to_string());
    if (L.up) {
        L.deconv.forward_into(xi, y, i * out, ctx);
    } else {
        Tensor t = L.conv.forward(xi, ctx);
        P3D_CHECK(t.dim(2) == H && t.dim(3) == W, "SECONDFPN level ", i, " gives ", t.shape().to_string(),
                  ", level 0 gives ", H, "x", W);
        for (int64_t b = 0; b < n; ++b)
            std::memcpy(y.data() + (b * y.dim(1) + (int64_t)i * out) * H * W, t.data() + b * out * H * W,
                        sizeof(float) * out * H * W);
    }
}

Tensor SecondFpn::forward(const Tensor* xs, int n_levels, Ctx& ctx) const {
    P3D_CHECK(n_levels == (int)levels.size(), "SECONDFPN has ", levels.size(), " levels, got ", n_levels);
    Tensor y = alloc_output(xs[0], ctx);
    for (int i = 0; i < n_levels; ++i) forward_level(i, xs[i], y, ctx);
    return y;
}

}  // namespace p3d
