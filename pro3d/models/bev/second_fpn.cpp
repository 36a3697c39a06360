#include "pro3d/models/bev/second_fpn.h"

#include <cmath>
#include <cstring>

#include "engine/parallel.h"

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

void pixel_shuffle_into_nchw_f32(const float* t, int n, int cout, int s, int h, int w, float* y, int ytotal, int c0) {
    const int64_t OH = (int64_t)h * s, OW = (int64_t)w * s;
    parallel_for((int64_t)n * cout, [&](int64_t job) {
        const int b = (int)(job / cout), co = (int)(job % cout);
        float* yo = y + ((int64_t)b * ytotal + c0 + co) * OH * OW;
        for (int i = 0; i < s; ++i)
            for (int j = 0; j < s; ++j) {
                const float* tp = t + (((int64_t)b * cout + co) * s * s + i * s + j) * h * w;
                for (int oh = 0; oh < h; ++oh) {
                    float* yr = yo + (oh * s + i) * OW + j;
                    const float* tr = tp + (int64_t)oh * w;
                    for (int ow = 0; ow < w; ++ow) yr[(int64_t)ow * s] = tr[ow];
                }
            }
    });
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
