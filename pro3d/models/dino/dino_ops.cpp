#include "pro3d/models/dino/dino_ops.h"

#include <algorithm>

#include "engine/parallel.h"

namespace p3d::dino {

void proposals_f32(int levels, const int64_t* h, const int64_t* w, float* logit, uint8_t* valid) {
    int64_t t = 0;
    for (int l = 0; l < levels; ++l) {
        // float32 like the reference: grid = (linspace(0, W-1) + 0.5) / W, wh = 0.05f * 2^l
        const float wh = 0.05f * (float)(1 << l);
        const float fw = (float)w[l], fh = (float)h[l];
        for (int64_t i = 0; i < h[l]; ++i)
            for (int64_t j = 0; j < w[l]; ++j, ++t) {
                const float p[4] = {((float)j + 0.5f) / fw, ((float)i + 0.5f) / fh, wh, wh};
                bool ok = true;
                for (float v : p) ok = ok && v > 0.01f && v < 0.99f;
                valid[t] = ok ? 1 : 0;
                for (int c = 0; c < 4; ++c) logit[t * 4 + c] = ok ? std::log(p[c] / (1.f - p[c])) : INFINITY;
            }
    }
}

static bool before(const float* x, int32_t a, int32_t b) {
    // descending by value, ties by index; NaN sorts last (never produced by the model)
    const float va = x[a], vb = x[b];
    if (va > vb) return true;
    if (va < vb) return false;
    if (std::isnan(va) != std::isnan(vb)) return !std::isnan(va);
    return a < b;
}

void topk_desc_f32(int64_t n, const float* x, int64_t k, int32_t* idx, int32_t* scratch) {
    for (int64_t i = 0; i < n; ++i) scratch[i] = (int32_t)i;
    std::partial_sort(scratch, scratch + k, scratch + n, [x](int32_t a, int32_t b) { return before(x, a, b); });
    std::copy(scratch, scratch + k, idx);
}

void topk_desc_f32_ref(int64_t n, const float* x, int64_t k, int32_t* idx) {
    for (int64_t r = 0; r < k; ++r) {
        int32_t best = -1;
        for (int64_t i = 0; i < n; ++i) {
            bool taken = false;
            for (int64_t s = 0; s < r && !taken; ++s) taken = idx[s] == (int32_t)i;
            if (taken) continue;
            if (best < 0 || before(x, (int32_t)i, best)) best = (int32_t)i;
        }
        idx[r] = best;
    }
}

void row_max_f32(int64_t rows, int64_t n, const float* x, float* out) {
    parallel_for_range(rows, 256, [&](int64_t b, int64_t e) {
        for (int64_t r = b; r < e; ++r) {
            const float* p = x + r * n;
            float m = p[0];
            for (int64_t c = 1; c < n; ++c) m = p[c] > m ? p[c] : m;
            out[r] = m;
        }
    });
}

void box_refine_f32(int64_t q, const float* delta, const float* ref, float eps, float* out) {
    for (int64_t i = 0; i < q * 4; ++i) out[i] = sigmoid_f32(delta[i] + inverse_sigmoid_f32(ref[i], eps));
}

void transpose_f32(int64_t rows, int64_t cols, const float* src, float* dst) {
    constexpr int64_t B = 32;
    const int64_t rb = (rows + B - 1) / B;
    parallel_for(rb, [&](int64_t bi) {
        const int64_t r0 = bi * B, r1 = std::min(rows, r0 + B);
        for (int64_t c0 = 0; c0 < cols; c0 += B) {
            const int64_t c1 = std::min(cols, c0 + B);
            for (int64_t r = r0; r < r1; ++r)
                for (int64_t c = c0; c < c1; ++c) dst[c * rows + r] = src[r * cols + c];
        }
    });
}

void post_process_f32(int64_t q, int64_t c, const float* logits, const float* boxes, int64_t k, float img_h,
                      float img_w, float* dets, float* prob, int32_t* idx_scratch, int32_t* top) {
    const int64_t n = q * c;
    for (int64_t i = 0; i < n; ++i) prob[i] = sigmoid_f32(logits[i]);
    topk_desc_f32(n, prob, k, top, idx_scratch);
    for (int64_t r = 0; r < k; ++r) {
        const int64_t qi = top[r] / c, label = top[r] % c;
        const float* b = boxes + qi * 4;
        float* d = dets + r * 6;
        // box_cxcywh_to_xyxy, then * (w, h, w, h), both in float32 as the reference
        d[0] = (b[0] - 0.5f * b[2]) * img_w;
        d[1] = (b[1] - 0.5f * b[3]) * img_h;
        d[2] = (b[0] + 0.5f * b[2]) * img_w;
        d[3] = (b[1] + 0.5f * b[3]) * img_h;
        d[4] = prob[top[r]];
        d[5] = (float)label;
    }
}

}  // namespace p3d::dino
