#pragma once
// Small DINO-specific kernels (query selection, box refinement, post-processing). Raw pointers,
// no allocation (callers pass scratch), IEEE semantics: +inf proposal logits stay +inf and
// sigmoid(+inf) = 1 exactly, as in PyTorch (the project builds without -ffast-math).
#include <cmath>
#include <cstdint>

#include "engine/kernels/select.h"

namespace p3d::dino {

using p3d::row_max_f32;
using p3d::topk_desc_f32;
using p3d::topk_desc_f32_ref;
using p3d::transpose_f32;

inline float sigmoid_f32(float x) { return 1.f / (1.f + std::exp(-x)); }
// DINO's inverse_sigmoid: x clamped to [0, 1], then log(max(x, eps) / max(1 - x, eps)).
inline float inverse_sigmoid_f32(float x, float eps) {
    x = x < 0.f ? 0.f : (x > 1.f ? 1.f : x);
    float a = x < eps ? eps : x, b = 1.f - x;
    b = b < eps ? eps : b;
    return std::log(a / b);
}

// gen_encoder_output_proposals without padding, levels (h[l], w[l]) concatenated:
//   p = ((j + 0.5) / W_l, (i + 0.5) / H_l, 0.05 * 2^l, 0.05 * 2^l);
//   valid = all p in (0.01, 0.99); logit[t] = log(p / (1 - p)) if valid else +inf (all four).
// logit [N, 4]; valid [N] (1 / 0).
void proposals_f32(int levels, const int64_t* h, const int64_t* w, float* logit, uint8_t* valid);

// Iterative box refinement: out[q, c] = sigmoid(delta[q, c] + inverse_sigmoid(ref[q, c], eps)),
// delta, ref, out [q, 4].
void box_refine_f32(int64_t q, const float* delta, const float* ref, float eps, float* out);

// DINO PostProcess: scores = sigmoid(logits) over the flattened [Q, C]; top `k`; query = i / C,
// label = i % C; box cxcywh -> xyxy times (img_w, img_h, img_w, img_h).
// logits [Q, C], boxes [Q, 4] -> dets [k, 6] rows (x0, y0, x1, y1, score, label).
// scratch: Q*C floats + Q*C int32 + k int32.
void post_process_f32(int64_t q, int64_t c, const float* logits, const float* boxes, int64_t k, float img_h,
                      float img_w, float* dets, float* prob_scratch, int32_t* idx_scratch, int32_t* top_scratch);

}  // namespace p3d::dino
