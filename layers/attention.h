#pragma once
// Multi-head attention in the two forms the models use:
//  * MultiheadAttention: torch.nn.MultiheadAttention (DINO decoder self-attention): packed
//    in_proj_weight [3d, d] in [q; k; v] order, in_proj_bias [3d], out_proj; scale 1/sqrt(d/heads).
//  * SamAttention: segment_anything.modeling.transformer.Attention: separate q_proj/k_proj/v_proj
//    d -> internal = d / downsample_rate, out_proj internal -> d; scale 1/sqrt(internal/heads).
// Masks: key_padding_mask [B, Lk], nonzero = padding (set to -inf before the softmax);
// attn_mask [Lq, Lk], additive float (-inf = not allowed; convert a bool mask with -inf for True).
// A query with every key masked outputs out_proj.bias (PyTorch gives NaN; docs/attention.md).
#include <cstdint>
#include <string>

#include "engine/ctx.h"
#include "layers/linear.h"
#include "weights_io/weight_store.h"

namespace p3d {

// Token layout of [.., .., d] tensors: batch-first [B, L, d] or sequence-first [L, B, d]
// (nn.MultiheadAttention's default, DINO's decoder).
enum class SeqLayout { batch_first, seq_first };

struct MultiheadAttention {
    int64_t d = 0, heads = 0;
    Linear q_proj, k_proj, v_proj;  // rows 0..d, d..2d, 2d..3d of in_proj_weight / in_proj_bias
    Linear out_proj;                // out_proj.weight [d, d], out_proj.bias [d]

    // Reads prefix.in_proj_weight [3d, d], prefix.in_proj_bias [3d], prefix.out_proj.{weight,bias}.
    void load(WeightStore& ws, const std::string& prefix, int64_t d, int64_t heads);
    // query [Lq, B, d] / key, value [Lk, B, d] (seq_first) or [B, L, d] (batch_first) -> like query.
    Tensor forward(const Tensor& query, const Tensor& key, const Tensor& value, Ctx& ctx,
                   SeqLayout layout = SeqLayout::seq_first, const Tensor* key_padding_mask = nullptr,
                   const Tensor* attn_mask = nullptr) const;
};

struct SamAttention {
    int64_t d = 0, internal = 0, heads = 0;
    Linear q_proj, k_proj, v_proj;  // [internal, d] each, with bias
    Linear out_proj;                // [d, internal], with bias

    // Reads prefix.{q,k,v,out}_proj.{weight,bias}; internal = d / downsample_rate.
    void load(WeightStore& ws, const std::string& prefix, int64_t d, int64_t heads, int64_t downsample_rate = 1);
    // q [B, Lq, d], k [B, Lk, d], v [B, Lk, d] (batch-first, as in SAM) -> [B, Lq, d].
    Tensor forward(const Tensor& q, const Tensor& k, const Tensor& v, Ctx& ctx,
                   const Tensor* key_padding_mask = nullptr) const;
};

// Runs the fused attention core on projected q/k/v (head-major channels) with the layer's masks
// checked: q [.., .., c], k/v [.., .., c] in `layout`; returns [.., .., c] like q. Shared by both forms.
Tensor attention_core(const Tensor& q, const Tensor& k, const Tensor& v, int64_t heads, float scale, Ctx& ctx,
                      SeqLayout layout, const Tensor* key_padding_mask, const Tensor* attn_mask);

}  // namespace p3d
