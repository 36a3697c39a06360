#include "pro3d/models/dino/dino_ops.h"

#include <algorithm>
#include <cmath>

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

void box_refine_f32(int64_t q, const float* delta, const float* ref, float eps, float* out) {
    for (int64_t i = 0; i < q * 4; ++i) out[i] = sigmoid_f32(delta[i] + inverse_sigmoid_f32(ref[i], eps));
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
