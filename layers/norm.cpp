#include "layers/norm.h"

#include "engine/kernels/norm.h"

namespace p3d {

void LayerNorm::load(WeightStore& ws, const std::string& prefix, int64_t d_, float eps_, bool affine) {
    P3D_CHECK(d_ > 0, prefix, ": LayerNorm size ", d_);
    d = d_;
    eps = eps_;
    weight = bias = Tensor();
    if (affine) {
        weight = ws.get(prefix + ".weight", {d});
        bias = ws.get(prefix + ".bias", {d});
    }
}

Tensor LayerNorm::forward(const Tensor& x, Ctx& ctx) const {
    P3D_CHECK(x.ndim() >= 1 && x.dim(-1) == d, "LayerNorm expects [..., ", d, "], got ", x.shape().to_string());
    Tensor y = ctx.arena.alloc(x.shape());
    layernorm_rows_f32(x.numel() / d, d, x.data(), nullptr, weight.data(), bias.data(), eps, y.data());
    return y;
}

Tensor LayerNorm::forward_add(const Tensor& x, const Tensor& residual, Ctx& ctx) const {
    P3D_CHECK(x.ndim() >= 1 && x.dim(-1) == d, "LayerNorm expects [..., ", d, "], got ", x.shape().to_string());
    P3D_CHECK(residual.shape() == x.shape(), "LayerNorm residual ", residual.shape().to_string(), " vs ",
              x.shape().to_string());
    Tensor y = ctx.arena.alloc(x.shape());
    layernorm_rows_f32(x.numel() / d, d, x.data(), residual.data(), weight.data(), bias.data(), eps, y.data());
    return y;
}

void LayerNorm::forward_rows_inplace(int64_t rows, float* x) const {
    layernorm_rows_f32(rows, d, x, nullptr, weight.data(), bias.data(), eps, x);
}

void GroupNorm::load(WeightStore& ws, const std::string& prefix, int64_t groups_, int64_t c_, float eps_,
                     bool affine) {
    P3D_CHECK(groups_ > 0 && c_ > 0 && c_ % groups_ == 0, prefix, ": GroupNorm(", groups_, ", ", c_,
              "): channels must be a multiple of groups");
    groups = groups_;
    c = c_;
    eps = eps_;
    weight = bias = Tensor();
    if (affine) {
        weight = ws.get(prefix + ".weight", {c});
        bias = ws.get(prefix + ".bias", {c});
    }
}

Tensor GroupNorm::forward(const Tensor& x, Ctx& ctx) const {
    P3D_CHECK(x.ndim() >= 2 && x.dim(1) == c, "GroupNorm expects [N, ", c, ", ...], got ", x.shape().to_string());
    const int64_t n = x.dim(0), hw = n * c != 0 ? x.numel() / (n * c) : 0;
    Tensor y = ctx.arena.alloc(x.shape());
    if (hw > 0) groupnorm_nchw_f32(n, c, hw, groups, x.data(), weight.data(), bias.data(), eps, y.data());
    return y;
}

}  // namespace p3d
