#include "layers/deform_attn.h"

#include <algorithm>

#include "engine/kernels/gemm_bf16.h"
#include "engine/parallel.h"

namespace p3d {

void MSDeformAttn::load(WeightStore& ws, const std::string& prefix, int64_t d_, int64_t heads_, int64_t levels_,
                        int64_t points_) {
    P3D_CHECK(d_ > 0 && heads_ > 0 && d_ % heads_ == 0, prefix, ": MSDeformAttn d ", d_, " not divisible by ",
              heads_, " heads");
    P3D_CHECK(levels_ >= 1 && levels_ <= MsdaLevels::kMax && points_ >= 1, prefix, ": MSDeformAttn levels ",
              levels_, " points ", points_);
    d = d_;
    heads = heads_;
    levels = levels_;
    points = points_;
    sampling_offsets.load(ws, prefix + ".sampling_offsets", d, heads * levels * points * 2, true);
    attention_weights.load(ws, prefix + ".attention_weights", d, heads * levels * points, true);
    value_proj.load(ws, prefix + ".value_proj", d, d, true);
    output_proj.load(ws, prefix + ".output_proj", d, d, true);
}

Tensor MSDeformAttn::forward(const Tensor& query, const Tensor& ref, const Tensor& input, const MsdaLevels& lv,
                             const Tensor* padding_mask, Ctx& ctx, SeqLayout q_layout, SeqLayout v_layout,
                             Tensor* sampled) const {
    const bool qbf = q_layout == SeqLayout::batch_first, vbf = v_layout == SeqLayout::batch_first;
    P3D_CHECK(query.ndim() == 3 && query.dim(2) == d, "MSDeformAttn query ", query.shape().to_string(),
              ", expected [.., .., ", d, "]");
    const int64_t B = qbf ? query.dim(0) : query.dim(1), lq = qbf ? query.dim(1) : query.dim(0);
    P3D_CHECK(lv.n == levels, "MSDeformAttn has ", levels, " levels, got spatial shapes of ", lv.n);
    P3D_CHECK(ref.ndim() == 4 && ref.dim(0) == query.dim(0) && ref.dim(1) == query.dim(1) && ref.dim(2) == levels &&
                  (ref.dim(3) == 2 || ref.dim(3) == 4),
              "MSDeformAttn reference points ", ref.shape().to_string(), " for query ", query.shape().to_string(),
              " and ", levels, " levels (last dim 2 or 4)");
    const int64_t N = lv.tokens();
    P3D_CHECK(input.ndim() == 3 && input.dim(2) == d && (vbf ? input.dim(0) == B && input.dim(1) == N
                                                              : input.dim(0) == N && input.dim(1) == B),
              "MSDeformAttn input ", input.shape().to_string(), ", expected ", N, " tokens of ", d, " for batch ", B);
    if (padding_mask)
        P3D_CHECK(padding_mask->shape() == Shape({B, N}), "MSDeformAttn padding mask ",
                  padding_mask->shape().to_string(), ", expected [", B, ", ", N, "]");

    // --precision bf16: the gathers read V rounded to bf16 (half the bytes; docs/precision.md), and
    // value_proj writes it so straight from its kernel where it can (one K-block)
    const bool vb16 = value_proj.w.bf16 && d % 2 == 0;
    Tensor vb;  // bf16 bits, two per float
    if (vb16 && gemm_bf16_b16_fits(value_proj.w)) {
        vb = ctx.arena.alloc({input.numel() / 2});
        uint16_t* vh = reinterpret_cast<uint16_t*>(vb.data());
        gemm_bf16_packed_b16(input.numel() / d, input.data(), d, value_proj.w, value_proj.bias.data(), value_proj.act,
                             vh, d);
    }
    Tensor v = vb.defined() ? Tensor() : value_proj.forward(input, ctx);
    // masked_fill(mask[..., None], 0): padded tokens carry no value (bf16 +0 is all zero bits too)
    auto mask_rows = [&](auto* val) {
        const float* pm = padding_mask->data();
        for (int64_t b = 0; b < B; ++b)
            for (int64_t n = 0; n < N; ++n)
                if (pm[b * N + n] != 0.f) std::fill_n(val + (vbf ? b * N + n : n * B + b) * d, d, 0);
    };
    if (padding_mask) {
        if (v.defined())
            mask_rows(v.data());
        else
            mask_rows(reinterpret_cast<uint16_t*>(vb.data()));
    }
    Tensor off = sampling_offsets.forward(query, ctx);
    Tensor logits = attention_weights.forward(query, ctx);
    Tensor core = ctx.arena.alloc(query.shape());
    MsdaShape s;
    s.batch = B;
    s.lq = lq;
    s.heads = heads;
    s.points = points;
    s.dh = d / heads;
    s.ref_dim = (int)ref.dim(3);
    s.q_sb = qbf ? lq : 1;
    s.q_st = qbf ? 1 : B;
    s.v_sb = vbf ? N : 1;
    s.v_st = vbf ? 1 : B;
    if (vb16) {
        auto t = ctx.prof.scope("attn.msda_sample");
        if (!vb.defined()) {  // value_proj in several K-blocks: its fp32 output rounded here
            vb = ctx.arena.alloc({v.numel() / 2});
            uint16_t* vh = reinterpret_cast<uint16_t*>(vb.data());
            parallel_for_range(v.numel() / d, 64, [&](int64_t r0, int64_t r1) {
                gkb::convert_rows(v.data() + r0 * d, d, (int)(r1 - r0), (int)d,
                                  reinterpret_cast<uint32_t*>(vh + r0 * d), d / 2);
            });
        }
        ms_deform_attn_bf16v(s, lv, reinterpret_cast<const uint16_t*>(vb.data()), ref.data(), off.data(), logits.data(),
                             core.data());
    } else {
        auto t = ctx.prof.scope("attn.msda_sample");
        ms_deform_attn_f32(s, lv, v.data(), ref.data(), off.data(), logits.data(), core.data());
    }
    if (sampled) *sampled = core;
    return output_proj.forward(core, ctx);
}

}  // namespace p3d
