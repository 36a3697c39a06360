#include "layers/conv.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "engine/kernels/conv2d_small.h"
#include "layers/precision.h"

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

namespace {
// Reads prefix.weight [cout, cin/groups, kh, kw] (+ .bias) and folds the BatchNorm into them.
void read_folded(WeightStore& ws, const std::string& prefix, const Conv2dGeom& g, bool has_bias, const BnSpec& bn,
                 float* wt, float* bias) {
    Tensor w = ws.get(prefix + ".weight", {g.cout, g.cin / g.groups, g.kh, g.kw});
    const int64_t per = w.numel() / g.cout;
    std::copy(w.data(), w.data() + w.numel(), wt);
    std::fill(bias, bias + g.cout, 0.f);
    if (has_bias) {
        Tensor b = ws.get(prefix + ".bias", {g.cout});
        std::copy(b.data(), b.data() + g.cout, bias);
    }
    if (!bn.prefix.empty()) {
        Tensor scale, shift;
        load_bn_affine(ws, bn.prefix, g.cout, bn.eps, scale, shift);
        for (int64_t o = 0; o < g.cout; ++o) {
            for (int64_t k = 0; k < per; ++k) wt[o * per + k] *= scale.data()[o];
            bias[o] = bias[o] * scale.data()[o] + shift.data()[o];
        }
    }
}
void check_geom(const Conv2dGeom& geom, const std::string& prefix) {
    P3D_CHECK(geom.cin > 0 && geom.cout > 0 && geom.groups > 0 && geom.cin % geom.groups == 0 &&
                  geom.cout % geom.groups == 0,
              prefix, ": bad conv geometry");
}
}  // namespace

void Conv2d::load(WeightStore& ws, const std::string& prefix, const Conv2dGeom& geom, bool has_bias,
                  const BnSpec& bn, Act a) {
    load_stacked(ws, {prefix}, geom, has_bias, {bn}, a);
}

void Conv2d::load_stacked(WeightStore& ws, const std::vector<std::string>& prefixes, const Conv2dGeom& geom,
                          bool has_bias, const std::vector<BnSpec>& bns, Act a) {
    P3D_CHECK(!prefixes.empty() && bns.size() == prefixes.size() && (geom.groups == 1 || prefixes.size() == 1),
              "stacked conv: bad arguments");
    check_geom(geom, prefixes[0]);
    const int n = (int)prefixes.size();
    g = geom;
    g.cout = geom.cout * n;
    act = a;
    const int64_t per = (int64_t)(geom.cin / geom.groups) * geom.kh * geom.kw;
    Tensor wt = Tensor::empty({g.cout, g.cin / g.groups, g.kh, g.kw});
    bias = Tensor::empty({g.cout});
    for (int i = 0; i < n; ++i)
        read_folded(ws, prefixes[i], geom, has_bias, bns[i], wt.data() + (int64_t)i * geom.cout * per,
                    bias.data() + (int64_t)i * geom.cout);
    check_precision(ws.precision);
    w = conv2d_pack(g, wt.data(), KernelIsa::best, WinoMode::auto_, ws.wino_weights, 0, conv_precision(ws.precision, g));
#ifdef P3D_HAVE_GEMM_F16
    wh = PackedConvH{};
    if (ws.precision == Precision::fp16fma && !w.wino_ok && !conv2d_small_cout_applies(g)) {
        wh = conv2d_pack_h(g, wt.data());
        w.packed = Tensor();  // never read: every call takes the fp16 path
    }
#endif
}

Conv2dShape Conv2d::call_shape(const Tensor& x) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(1) == g.cin, "conv expects [N, ", g.cin, ", H, W], got ", x.shape().to_string());
    Conv2dShape s{g, (int)x.dim(0), (int)x.dim(2), (int)x.dim(3)};
    P3D_CHECK(s.oh() > 0 && s.ow() > 0, "conv input ", x.shape().to_string(), " too small for the kernel");
    return s;
}

// Profiler stage of one call, by the path the kernel takes (names are literals).
static const char* conv_stage_kind(const Conv2dShape& s, const PackedConv& w, bool exact, bool f16) {
    if (f16) return s.g.kh == 1 && s.g.kw == 1 ? "conv.f16.1x1" : "conv.f16.kxk";
    if (conv2d_uses_winograd(s, w, exact)) return "conv.winograd";
    if (w.bf16) return s.g.kh == 1 && s.g.kw == 1 ? "conv.bf16.1x1" : "conv.bf16.kxk";
    if (s.g.kh == 1 && s.g.kw == 1) return s.g.sh == 1 && s.g.sw == 1 ? "conv.1x1" : "conv.1x1.strided";
    return s.g.sh == 1 && s.g.sw == 1 ? "conv.kxk" : "conv.kxk.strided";
}

// The profiler stage of a conv call: its path, and with Profiler::conv_shapes its geometry too.
static const char* conv_stage(const Conv2dShape& s, const PackedConv& w, Ctx& ctx, bool f16) {
    const char* kind = conv_stage_kind(s, w, ctx.exact, f16);
    if (!ctx.prof.conv_shapes) return kind;
    const Conv2dGeom& g = s.g;
    char buf[160];
    std::snprintf(buf, sizeof buf, "%s %d>%d k%dx%d s%d d%d g%d %dx%d", kind, g.cin, g.cout, g.kh, g.kw, g.sh, g.dh,
                  g.groups, s.h, s.w);
    return ctx.prof.intern(buf);
}

Tensor Conv2d::forward(const Tensor& x, Ctx& ctx, const Tensor* residual) const {
    const Conv2dShape s = call_shape(x);
    Tensor y = ctx.arena.alloc({x.dim(0), g.cout, s.oh(), s.ow()});
    if (residual) P3D_CHECK(residual->shape() == y.shape(), "residual ", residual->shape().to_string(), " vs output ", y.shape().to_string());
    auto t = ctx.prof.scope(ctx.prof.enabled ? conv_stage(s, w, ctx, fp16_fma()) : "");
#ifdef P3D_HAVE_GEMM_F16
    if (wh.defined()) {
        conv2d_nchw_f16(s, x.data(), wh, bias.data(), residual ? residual->data() : nullptr, act, y.data(), ctx.arena);
        return y;
    }
#endif
    conv2d_nchw_f32(s, x.data(), w, bias.data(), residual ? residual->data() : nullptr, act, y.data(), ctx.arena,
                    ctx.exact);
    return y;
}

Tensor Conv2d::forward_onto(const Tensor& x, Ctx& ctx, Tensor&& residual) const {
    const Conv2dShape s = call_shape(x);
    const Shape ys{x.dim(0), g.cout, s.oh(), s.ow()};
    P3D_CHECK(residual.shape() == ys, "residual ", residual.shape().to_string(), " vs output ", ys.to_string());
    // fp16fma: the k-blocks' partial sums go through y, so never over the residual
    if (fp16_fma() || residual.use_count() != 1 || residual.data() == x.data() ||
        !conv2d_residual_in_place_ok(s, w, ctx.exact))
        return forward(x, ctx, &residual);
    Tensor y = std::move(residual);
    auto t = ctx.prof.scope(ctx.prof.enabled ? conv_stage(s, w, ctx, false) : "");
    conv2d_nchw_f32(s, x.data(), w, bias.data(), y.data(), act, y.data(), ctx.arena, ctx.exact);
    return y;
}

}  // namespace p3d
