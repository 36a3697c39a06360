#pragma once
// MSDeformAttn (Deformable-DETR / DINO multi-scale deformable attention, docs/attention.md):
//   V = value_proj(input), zeroed at padded tokens; offsets = sampling_offsets(query);
//   logits = attention_weights(query); out = output_proj(ms_deform_attn_f32(V, ref, offsets, logits)).
// Under --precision bf16 (value_proj packed bf16) the sampling reads V rounded to bf16
// (ms_deform_attn_bf16v).
// State-dict names under `prefix`: sampling_offsets, attention_weights, value_proj, output_proj
// (.weight/.bias each).
#include <cstdint>
#include <string>

#include "engine/ctx.h"
#include "engine/kernels/deform_attn.h"
#include "layers/attention.h"
#include "layers/linear.h"
#include "weights_io/weight_store.h"

namespace p3d {

struct MSDeformAttn {
    int64_t d = 256, heads = 8, levels = 4, points = 4;
    Linear sampling_offsets;   // d -> heads*levels*points*2
    Linear attention_weights;  // d -> heads*levels*points
    Linear value_proj;         // d -> d
    Linear output_proj;        // d -> d

    void load(WeightStore& ws, const std::string& prefix, int64_t d = 256, int64_t heads = 8, int64_t levels = 4,
              int64_t points = 4);

    // query [B, Lq, d]; ref [B, Lq, L, 2] (x, y) or [B, Lq, L, 4] (cx, cy, w, h), normalised to
    // [0, 1] of the padded map (already multiplied by the valid ratios); input [B, N, d] with
    // N = lv.tokens(); padding_mask [B, N] nonzero = padding, or null. -> [B, Lq, d].
    // q_layout seq_first: query [Lq, B, d], ref [Lq, B, L, r], output [Lq, B, d];
    // v_layout seq_first: input [N, B, d] (the mask stays [B, N]).
    // sampled (optional, for golden stage checks): receives the core output before output_proj.
    Tensor forward(const Tensor& query, const Tensor& ref, const Tensor& input, const MsdaLevels& lv,
                   const Tensor* padding_mask, Ctx& ctx, SeqLayout q_layout = SeqLayout::batch_first,
                   SeqLayout v_layout = SeqLayout::batch_first, Tensor* sampled = nullptr) const;
};

}  // namespace p3d
