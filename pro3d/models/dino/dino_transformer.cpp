// DINO transformer: encoder, two-stage query selection, decoder with iterative box refinement.
// Batch 1, no padding: every token is valid for attention, valid ratios are 1 (docs/dino.md).
#include "engine/check.h"
#include "engine/parallel.h"
#include "pro3d/models/dino/dino_model.h"
#include "pro3d/models/dino/dino_ops.h"

namespace p3d::dino {

namespace {

// y = a + b, same shape, from the arena.
Tensor add(const Tensor& a, const Tensor& b, Ctx& ctx) {
    P3D_CHECK(a.shape() == b.shape(), "add: ", a.shape().to_string(), " vs ", b.shape().to_string());
    Tensor y = ctx.arena.alloc(a.shape());
    const float *pa = a.data(), *pb = b.data();
    float* py = y.data();
    parallel_for_range(a.numel(), 1 << 14, [&](int64_t s, int64_t e) {
        for (int64_t i = s; i < e; ++i) py[i] = pa[i] + pb[i];
    });
    return y;
}

constexpr float kInvSigmoidEps = 1e-3f;  // DINO's inverse_sigmoid eps (Deformable DETR: 1e-5)

}  // namespace

Tensor DinoModel::encoder(const Tensor& src_in, const Tensor& pos, const MsdaLevels& lv, Ctx& ctx) const {
    auto t = ctx.prof.scope("dino.encoder");
    const int64_t N = lv.tokens(), L = lv.n;
    // Reference points: each token's own pixel centre ((j + 0.5) / W_l, (i + 0.5) / H_l) on every level
    // (valid ratios 1). float32 division as in TransformerEncoder.get_reference_points.
    Tensor ref = ctx.arena.alloc({1, N, L, 2});
    float* r = ref.data();
    for (int l = 0; l < L; ++l) {
        const float fh = (float)lv.h[l], fw = (float)lv.w[l];
        for (int64_t i = 0; i < lv.h[l]; ++i)
            for (int64_t j = 0; j < lv.w[l]; ++j) {
                const int64_t tok = lv.start[l] + i * lv.w[l] + j;
                const float rx = ((float)j + 0.5f) / fw, ry = ((float)i + 0.5f) / fh;
                for (int64_t k = 0; k < L; ++k) {
                    r[(tok * L + k) * 2] = rx;
                    r[(tok * L + k) * 2 + 1] = ry;
                }
            }
    }
    Tensor src = src_in;
    for (const EncoderLayer& e : enc) {
        Tensor a;
        {
            auto ts = ctx.prof.scope("dino.encoder.self_attn");
            Tensor q = add(src, pos, ctx);
            a = e.self_attn.forward(q, ref, src, lv, nullptr, ctx);
        }
        {
            auto tn = ctx.prof.scope("dino.encoder.norm");
            src = e.norm1.forward_add(src, a, ctx);
        }
        a = Tensor();
        Tensor f;
        {
            auto tf = ctx.prof.scope("dino.encoder.ffn");
            f = feed_forward(e.linear1, e.linear2, src, ctx);
        }
        auto tn = ctx.prof.scope("dino.encoder.norm");
        src = e.norm2.forward_add(src, f, ctx);
    }
    return src;
}

Tensor DinoModel::select_queries(const Tensor& memory, const MsdaLevels& lv, Ctx& ctx, DinoTaps* taps,
                                 const TopkHook* topk_hook) const {
    auto t = ctx.prof.scope("dino.query_select");
    const int64_t N = lv.tokens(), d = cfg.d_model, Q = cfg.num_queries, C = cfg.num_classes;
    Tensor prop = ctx.arena.alloc({N, 4});
    Tensor valid_buf = ctx.arena.alloc({(N + 3) / 4});
    uint8_t* valid = reinterpret_cast<uint8_t*>(valid_buf.data());
    proposals_f32(lv.n, lv.h, lv.w, prop.data(), valid);
    // Border proposals: memory rows zeroed (their class score becomes the constant
    // class_head(LN(enc_output.bias)), so top-k may still pick them), box logit +inf.
    Tensor om = ctx.arena.alloc({1, N, d});
    {
        const float* m = memory.data();
        float* o = om.data();
        parallel_for_range(N, 256, [&](int64_t s, int64_t e) {
            for (int64_t i = s; i < e; ++i)
                for (int64_t c = 0; c < d; ++c) o[i * d + c] = valid[i] ? m[i * d + c] : 0.f;
        });
    }
    Tensor out_mem = enc_output.forward(om, ctx);
    om = Tensor();
    enc_output_norm.forward_rows_inplace(N, out_mem.data());
    Tensor cls = enc_class.forward(out_mem, ctx);  // [1, N, C]
    Tensor score = ctx.arena.alloc({1, N});
    row_max_f32(N, C, cls.data(), score.data());
    cls = Tensor();
    Tensor idx_buf = ctx.arena.alloc({Q}), scratch = ctx.arena.alloc({N});
    int32_t* idx = reinterpret_cast<int32_t*>(idx_buf.data());
    topk_desc_f32(N, score.data(), Q, idx, reinterpret_cast<int32_t*>(scratch.data()));
    if (topk_hook) {
        (*topk_hook)(N, score.data(), Q, idx);
        for (int64_t q = 0; q < Q; ++q)
            P3D_CHECK(idx[q] >= 0 && idx[q] < N, "top-k hook: index ", idx[q], " outside [0, ", N, ")");
    }
    // The bbox head runs on the Q selected rows only (row-wise identical to running it on all N).
    Tensor sel = ctx.arena.alloc({1, Q, d});
    for (int64_t q = 0; q < Q; ++q)
        for (int64_t c = 0; c < d; ++c) sel.data()[q * d + c] = out_mem.data()[(int64_t)idx[q] * d + c];
    Tensor delta = enc_bbox.forward(sel, ctx);  // [1, Q, 4]
    Tensor ref_unsig = ctx.arena.alloc({1, Q, 4});
    for (int64_t q = 0; q < Q; ++q)
        for (int c = 0; c < 4; ++c)
            ref_unsig.data()[q * 4 + c] = delta.data()[q * 4 + c] + prop.data()[(int64_t)idx[q] * 4 + c];
    if (taps) {
        (*taps)["enc_class_max"] = score;
        Tensor ti = ctx.arena.alloc({1, Q});
        for (int64_t q = 0; q < Q; ++q) ti.data()[q] = (float)idx[q];
        (*taps)["topk_idx"] = ti;
        (*taps)["query_ref_unsig"] = ref_unsig;
    }
    return ref_unsig;
}

DinoOutput DinoModel::decoder(const Tensor& memory, const Tensor& ref_unsig, const MsdaLevels& lv, Ctx& ctx,
                              DinoTaps* taps) const {
    auto t = ctx.prof.scope("dino.decoder");
    const int64_t Q = cfg.num_queries, d = cfg.d_model, L = lv.n;
    Tensor tgt = ctx.arena.alloc({1, Q, d});
    tgt.copy_from(tgt_embed);
    Tensor ref = ctx.arena.alloc({1, Q, 4});
    for (int64_t i = 0; i < Q * 4; ++i) ref.data()[i] = sigmoid_f32(ref_unsig.data()[i]);
    DinoOutput out;
    const int n = (int)dec.size();
    for (int li = 0; li < n; ++li) {
        const DecoderLayer& e = dec[(size_t)li];
        // the same box on every level (valid ratios 1): [1, Q, L, 4]
        Tensor ref_in = ctx.arena.alloc({1, Q, L, 4});
        for (int64_t q = 0; q < Q; ++q)
            for (int64_t l = 0; l < L; ++l)
                for (int c = 0; c < 4; ++c) ref_in.data()[(q * L + l) * 4 + c] = ref.data()[q * 4 + c];
        Tensor qse = query_sine_embed(ref, ctx, d / 2, 10000.f);  // [1, Q, 2d], order (y, x, w, h)
        Tensor qpos = ref_point_head.forward(qse, ctx);
        qse = Tensor();
        Tensor q = add(tgt, qpos, ctx);
        Tensor sa = e.self_attn.forward(q, q, tgt, ctx, SeqLayout::batch_first);
        tgt = e.norm2.forward_add(tgt, sa, ctx);
        sa = Tensor();
        q = add(tgt, qpos, ctx);
        Tensor ca = e.cross_attn.forward(q, ref_in, memory, lv, nullptr, ctx);
        q = Tensor();
        tgt = e.norm1.forward_add(tgt, ca, ctx);
        ca = Tensor();
        Tensor f = feed_forward(e.linear1, e.linear2, tgt, ctx);
        tgt = e.norm3.forward_add(tgt, f, ctx);
        // refinement uses the un-normed output; the heads use the normed one (and the old ref)
        Tensor delta = bbox_embed.forward(tgt, ctx);
        Tensor new_ref = ctx.arena.alloc({1, Q, 4});
        box_refine_f32(Q, delta.data(), ref.data(), kInvSigmoidEps, new_ref.data());
        if (taps || li == n - 1) {
            Tensor hs = dec_norm.forward(tgt, ctx);
            Tensor bd = bbox_embed.forward(hs, ctx);
            Tensor boxes = ctx.arena.alloc({1, Q, 4});
            box_refine_f32(Q, bd.data(), ref.data(), kInvSigmoidEps, boxes.data());
            Tensor logits = class_embed.forward(hs, ctx);
            if (taps) {
                const std::string p = "dec" + std::to_string(li);
                (*taps)[p + "_hs"] = hs;
                (*taps)[p + "_ref"] = new_ref;
                (*taps)[p + "_boxes"] = boxes;
                (*taps)[p + "_logits"] = logits;
            }
            if (li == n - 1) {
                out.logits = logits.reshape({Q, cfg.num_classes});
                out.boxes = boxes.reshape({Q, 4});
            }
        }
        ref = new_ref;
    }
    if (taps) {
        (*taps)["pred_logits"] = out.logits.reshape({1, Q, cfg.num_classes});
        (*taps)["pred_boxes"] = out.boxes.reshape({1, Q, 4});
    }
    return out;
}

}  // namespace p3d::dino
