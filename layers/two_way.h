#pragma once
// SAM's TwoWayAttentionBlock (segment_anything/modeling/transformer.py) in its first-layer form
// (skip_first_layer_pe = True), ReLU MLP; weights under SAM's attribute names:
//   prefix.self_attn.*, .norm1, .cross_attn_token_to_image.*, .norm2, .mlp.lin1/.lin2, .norm3,
//   .norm4, .cross_attn_image_to_token.*   (docs/pro3d.md "Fusion")
// With tokens T (query PE = T), image tokens X and image PE P:
//   q  = norm1(self_attn(T, T, T))
//   q  = norm2(q + t2i(q + T, X + P, X))
//   q  = norm3(q + mlp(q))
//   X' = norm4(X + i2t(X + P, q + T, q))
// The image-side projections (t2i k/v of X + P / X, i2t q of X + P) depend only on the image:
// prepare() computes them once, forward() runs one token set against them (call it once per
// prompt set: the joint sequence, or each prompt's own tokens).
#include <cstdint>
#include <string>

#include "engine/ctx.h"
#include "layers/attention.h"
#include "layers/linear.h"
#include "layers/norm.h"

namespace p3d {

struct TwoWayBlock {
    int64_t d = 0, heads = 0, mlp_dim = 0;
    SamAttention self_attn;                 // internal d
    SamAttention t2i, i2t;                  // cross_attn_token_to_image / _image_to_token, internal d / r
    Linear lin1, lin2;                      // mlp.lin1 [mlp, d] (ReLU), mlp.lin2 [d, mlp]
    LayerNorm norm1, norm2, norm3, norm4;   // [d], eps 1e-5

    // The block's per-image state (all [1, N, .] token-major, N = h * w).
    struct ImageSide {
        Tensor x;      // X [1, N, d]
        Tensor t2i_k;  // t2i.k_proj(X + P) [1, N, d/r]
        Tensor t2i_v;  // t2i.v_proj(X)     [1, N, d/r]
        Tensor i2t_q;  // i2t.q_proj(X + P) [1, N, d/r]
    };

    void load(WeightStore& ws, const std::string& prefix, int64_t d, int64_t heads, int64_t mlp_dim,
              int64_t downsample_rate);
    // x, pe [1, N, d] -> the image side (x is kept, not copied).
    void prepare(const Tensor& x, const Tensor& pe, Ctx& ctx, ImageSide& out) const;
    // tokens [1, T, d] (T >= 1) -> X' [1, N, d].
    Tensor forward(const ImageSide& img, const Tensor& tokens, Ctx& ctx) const;
};

// NCHW map [1, C, H, W] <-> tokens [1, H*W, C] (rows in raster order), into the arena.
Tensor nchw_to_tokens(const Tensor& x, Ctx& ctx);
Tensor tokens_to_nchw(const Tensor& t, int64_t h, int64_t w, Ctx& ctx);

}  // namespace p3d
