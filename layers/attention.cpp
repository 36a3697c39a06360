#include "layers/attention.h"

#include <cmath>

#include "engine/kernels/attention.h"
#include "engine/parallel.h"

namespace p3d {

namespace {

// (batch, length) of a [.., .., c] tensor in `layout`.
void batch_len(const Tensor& t, SeqLayout layout, int64_t& b, int64_t& l) {
    b = layout == SeqLayout::batch_first ? t.dim(0) : t.dim(1);
    l = layout == SeqLayout::batch_first ? t.dim(1) : t.dim(0);
}

// Floats between consecutive batches / tokens of a [.., .., c] tensor in `layout`.
void strides(SeqLayout layout, int64_t b, int64_t l, int64_t c, int64_t& sb, int64_t& st) {
    sb = layout == SeqLayout::batch_first ? l * c : c;
    st = layout == SeqLayout::batch_first ? c : b * c;
}

}  // namespace

Tensor attention_core(const Tensor& q, const Tensor& k, const Tensor& v, int64_t heads, float scale, Ctx& ctx,
                      SeqLayout layout, const Tensor* key_padding_mask, const Tensor* attn_mask) {
    P3D_CHECK(q.ndim() == 3 && k.ndim() == 3 && v.ndim() == 3, "attention expects 3-d q/k/v, got ",
              q.shape().to_string(), " ", k.shape().to_string(), " ", v.shape().to_string());
    const int64_t c = q.dim(2);
    P3D_CHECK(heads > 0 && c % heads == 0, "attention: ", c, " channels for ", heads, " heads");
    P3D_CHECK(k.shape() == v.shape() && k.dim(2) == c, "attention: key ", k.shape().to_string(), " / value ",
              v.shape().to_string(), " vs query ", q.shape().to_string());
    int64_t B, lq, bk, lk;
    batch_len(q, layout, B, lq);
    batch_len(k, layout, bk, lk);
    P3D_CHECK(bk == B, "attention: query batch ", B, " vs key batch ", bk);
    if (key_padding_mask)
        P3D_CHECK(key_padding_mask->shape() == Shape({B, lk}), "key_padding_mask ",
                  key_padding_mask->shape().to_string(), ", expected [", B, ", ", lk, "]");
    if (attn_mask)
        P3D_CHECK(attn_mask->shape() == Shape({lq, lk}), "attn_mask ", attn_mask->shape().to_string(),
                  ", expected [", lq, ", ", lk, "]");
    MhaShape s;
    s.batch = B;
    s.heads = heads;
    s.lq = lq;
    s.lk = lk;
    s.dh = c / heads;
    s.scale = scale;
    strides(layout, B, lq, c, s.q_sb, s.q_st);
    strides(layout, B, lk, c, s.k_sb, s.k_st);
    strides(layout, B, lk, c, s.v_sb, s.v_st);
    strides(layout, B, lq, c, s.o_sb, s.o_st);
    Tensor o = ctx.arena.alloc(q.shape());
    if (lk == 0) {  // no keys at all: every query is fully masked
        o.fill(0.f);
        return o;
    }
    const int threads = num_threads();
    Tensor scratch = ctx.arena.alloc({(int64_t)mha_scratch_floats(s, threads)});
    mha_f32(s, q.data(), k.data(), v.data(), key_padding_mask ? key_padding_mask->data() : nullptr,
            attn_mask ? attn_mask->data() : nullptr, o.data(), scratch.data(), threads);
    return o;
}

void MultiheadAttention::load(WeightStore& ws, const std::string& prefix, int64_t d_, int64_t heads_) {
    P3D_CHECK(d_ > 0 && heads_ > 0 && d_ % heads_ == 0, prefix, ": MultiheadAttention(", d_, ", ", heads_,
              "): d must be a multiple of heads");
    d = d_;
    heads = heads_;
    Tensor w = ws.get(prefix + ".in_proj_weight", {3 * d, d});
    Tensor b = ws.get(prefix + ".in_proj_bias", {3 * d});
    q_proj.load_raw(w.data(), b.data(), d, d, Act::none, ws.precision);
    k_proj.load_raw(w.data() + d * d, b.data() + d, d, d, Act::none, ws.precision);
    v_proj.load_raw(w.data() + 2 * d * d, b.data() + 2 * d, d, d, Act::none, ws.precision);
    out_proj.load(ws, prefix + ".out_proj", d, d, true);
}

Tensor MultiheadAttention::forward(const Tensor& query, const Tensor& key, const Tensor& value, Ctx& ctx,
                                   SeqLayout layout, const Tensor* key_padding_mask, const Tensor* attn_mask) const {
    P3D_CHECK(query.ndim() == 3 && query.dim(2) == d, "MultiheadAttention expects query [.., .., ", d, "], got ",
              query.shape().to_string());
    Tensor q = q_proj.forward(query, ctx);
    Tensor k = k_proj.forward(key, ctx);
    Tensor v = v_proj.forward(value, ctx);
    Tensor o = attention_core(q, k, v, heads, 1.f / std::sqrt((float)(d / heads)), ctx, layout, key_padding_mask,
                              attn_mask);
    return out_proj.forward(o, ctx);
}

void SamAttention::load(WeightStore& ws, const std::string& prefix, int64_t d_, int64_t heads_,
                        int64_t downsample_rate) {
    P3D_CHECK(d_ > 0 && heads_ > 0 && downsample_rate > 0 && d_ % downsample_rate == 0, prefix,
              ": SamAttention d ", d_, " not divisible by downsample_rate ", downsample_rate);
    d = d_;
    heads = heads_;
    internal = d / downsample_rate;
    P3D_CHECK(internal % heads == 0, prefix, ": SamAttention internal dim ", internal, " not divisible by ", heads,
              " heads");
    q_proj.load(ws, prefix + ".q_proj", d, internal, true);
    k_proj.load(ws, prefix + ".k_proj", d, internal, true);
    v_proj.load(ws, prefix + ".v_proj", d, internal, true);
    out_proj.load(ws, prefix + ".out_proj", internal, d, true);
}

Tensor SamAttention::forward(const Tensor& q, const Tensor& k, const Tensor& v, Ctx& ctx,
                             const Tensor* key_padding_mask) const {
    P3D_CHECK(q.ndim() == 3 && q.dim(2) == d && k.ndim() == 3 && k.dim(2) == d && v.ndim() == 3 && v.dim(2) == d,
              "SamAttention expects [B, L, ", d, "] q/k/v, got ", q.shape().to_string(), " ", k.shape().to_string(),
              " ", v.shape().to_string());
    Tensor qp = q_proj.forward(q, ctx);
    Tensor kp = k_proj.forward(k, ctx);
    Tensor vp = v_proj.forward(v, ctx);
    Tensor o = attention_core(qp, kp, vp, heads, 1.f / std::sqrt((float)(internal / heads)), ctx,
                              SeqLayout::batch_first, key_padding_mask, nullptr);
    return out_proj.forward(o, ctx);
}

}  // namespace p3d
