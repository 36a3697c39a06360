#include "layers/two_way.h"

#include <algorithm>
#include <cmath>

#include "engine/kernels/eltwise.h"
#include "engine/parallel.h"

namespace p3d {

void TwoWayBlock::load(WeightStore& ws, const std::string& prefix, int64_t d_, int64_t heads_, int64_t mlp_dim_,
                       int64_t r) {
    P3D_CHECK(d_ > 0 && heads_ > 0 && mlp_dim_ > 0 && r > 0, prefix, ": TwoWayBlock(d ", d_, ", heads ", heads_,
              ", mlp ", mlp_dim_, ", downsample ", r, ")");
    d = d_;
    heads = heads_;
    mlp_dim = mlp_dim_;
    self_attn.load(ws, prefix + ".self_attn", d, heads, 1);
    norm1.load(ws, prefix + ".norm1", d);
    t2i.load(ws, prefix + ".cross_attn_token_to_image", d, heads, r);
    norm2.load(ws, prefix + ".norm2", d);
    lin1.load(ws, prefix + ".mlp.lin1", d, mlp_dim, true, Act::relu);
    lin2.load(ws, prefix + ".mlp.lin2", mlp_dim, d, true);
    norm3.load(ws, prefix + ".norm3", d);
    norm4.load(ws, prefix + ".norm4", d);
    i2t.load(ws, prefix + ".cross_attn_image_to_token", d, heads, r);
}

namespace {

Tensor sum(const Tensor& a, const Tensor& b, Ctx& ctx) {
    P3D_CHECK(a.shape() == b.shape(), "two-way block: adding ", a.shape().to_string(), " and ", b.shape().to_string());
    Tensor y = ctx.arena.alloc(a.shape());
    add_f32(a.numel(), a.data(), b.data(), Act::none, y.data());
    return y;
}

float scale_of(const SamAttention& a) { return 1.f / std::sqrt((float)(a.internal / a.heads)); }

}  // namespace

void TwoWayBlock::prepare(const Tensor& x, const Tensor& pe, Ctx& ctx, ImageSide& out) const {
    P3D_CHECK(x.ndim() == 3 && x.dim(0) == 1 && x.dim(2) == d && pe.shape() == x.shape(),
              "TwoWayBlock expects image tokens and PE [1, N, ", d, "], got ", x.shape().to_string(), " / ",
              pe.shape().to_string());
    Tensor xp = sum(x, pe, ctx);
    out.x = x;
    out.t2i_k = t2i.k_proj.forward(xp, ctx);
    out.t2i_v = t2i.v_proj.forward(x, ctx);
    out.i2t_q = i2t.q_proj.forward(xp, ctx);
}

Tensor TwoWayBlock::forward(const ImageSide& img, const Tensor& tokens, Ctx& ctx) const {
    P3D_CHECK(tokens.ndim() == 3 && tokens.dim(0) == 1 && tokens.dim(1) >= 1 && tokens.dim(2) == d,
              "TwoWayBlock expects tokens [1, T >= 1, ", d, "], got ", tokens.shape().to_string());
    P3D_CHECK(img.x.ndim() == 3 && img.x.dim(2) == d, "TwoWayBlock: image side not prepared");
    // 1. self-attention without PE or residual (first layer)
    Tensor q = norm1.forward(self_attn.forward(tokens, tokens, tokens, ctx), ctx);
    // 2. tokens -> image
    {
        Tensor qp = t2i.q_proj.forward(sum(q, tokens, ctx), ctx);
        Tensor o = attention_core(qp, img.t2i_k, img.t2i_v, t2i.heads, scale_of(t2i), ctx, SeqLayout::batch_first,
                                  nullptr, nullptr);
        q = norm2.forward_add(q, t2i.out_proj.forward(o, ctx), ctx);
    }
    // 3. MLP
    q = norm3.forward_add(q, feed_forward(lin1, lin2, q, ctx), ctx);
    // 4. image -> tokens
    Tensor kp = i2t.k_proj.forward(sum(q, tokens, ctx), ctx);
    Tensor vp = i2t.v_proj.forward(q, ctx);
    q = Tensor();
    Tensor o = attention_core(img.i2t_q, kp, vp, i2t.heads, scale_of(i2t), ctx, SeqLayout::batch_first, nullptr,
                              nullptr);
    kp = Tensor();
    vp = Tensor();
    Tensor a = i2t.out_proj.forward(o, ctx);
    o = Tensor();
    return norm4.forward_add(img.x, a, ctx);
}

namespace {

// y[c * rows + r] = x[r * cols + c] for an x [rows, cols], in 32 x 32 tiles (both sides stay in
// cache; a plain strided loop misses on every element of the strided side), threaded over row tiles.
void transpose_f32(const float* x, int64_t rows, int64_t cols, float* y) {
    constexpr int64_t B = 32;
    parallel_for_range((rows + B - 1) / B, 1, [&](int64_t t0, int64_t t1) {
        for (int64_t r0 = t0 * B; r0 < std::min(rows, t1 * B); r0 += B)
            for (int64_t c0 = 0; c0 < cols; c0 += B) {
                const int64_t r1 = std::min(rows, r0 + B), c1 = std::min(cols, c0 + B);
                for (int64_t r = r0; r < r1; ++r)
                    for (int64_t c = c0; c < c1; ++c) y[c * rows + r] = x[r * cols + c];
            }
    });
}

}  // namespace

Tensor nchw_to_tokens(const Tensor& x, Ctx& ctx) {
    P3D_CHECK(x.ndim() == 4 && x.dim(0) == 1, "nchw_to_tokens expects [1, C, H, W], got ", x.shape().to_string());
    const int64_t C = x.dim(1), N = x.dim(2) * x.dim(3);
    Tensor t = ctx.arena.alloc({1, N, C});
    transpose_f32(x.data(), C, N, t.data());
    return t;
}

Tensor tokens_to_nchw(const Tensor& t, int64_t h, int64_t w, Ctx& ctx) {
    P3D_CHECK(t.ndim() == 3 && t.dim(0) == 1 && t.dim(1) == h * w, "tokens_to_nchw expects [1, ", h * w,
              ", C], got ", t.shape().to_string());
    const int64_t C = t.dim(2), N = h * w;
    Tensor x = ctx.arena.alloc({1, C, h, w});
    transpose_f32(t.data(), N, C, x.data());
    return x;
}

}  // namespace p3d
