#include "engine/kernels/channel_ops.h"

#include <algorithm>
#include <cmath>

#include "engine/parallel.h"

namespace p3d {

void softmax_channels_nchw_f32(float* x, int64_t n, int64_t c, int64_t hw) {
    const int64_t chunk = 64;
    const int64_t per = (hw + chunk - 1) / chunk;
    parallel_for(n * per, [&](int64_t job) {
        const int64_t b = job / per, p0 = (job % per) * chunk, p1 = std::min(hw, p0 + chunk);
        float* base = x + b * c * hw;
        float mx[64], sum[64];
        for (int64_t p = p0; p < p1; ++p) mx[p - p0] = base[p], sum[p - p0] = 0.f;
        for (int64_t k = 1; k < c; ++k)
            for (int64_t p = p0; p < p1; ++p) mx[p - p0] = std::max(mx[p - p0], base[k * hw + p]);
        for (int64_t k = 0; k < c; ++k)
            for (int64_t p = p0; p < p1; ++p) {
                const float e = std::exp(base[k * hw + p] - mx[p - p0]);
                base[k * hw + p] = e;
                sum[p - p0] += e;
            }
        for (int64_t p = p0; p < p1; ++p) sum[p - p0] = 1.f / sum[p - p0];
        for (int64_t k = 0; k < c; ++k)
            for (int64_t p = p0; p < p1; ++p) base[k * hw + p] *= sum[p - p0];
    });
}

void se_gate_nchw_f32(const float* x, const float* g, int64_t n, int64_t c, int64_t hw, float* y) {
    parallel_for(n * c, [&](int64_t j) {
        const float s = 1.f / (1.f + std::exp(-g[j]));
        const float* xi = x + j * hw;
        float* yo = y + j * hw;
        for (int64_t p = 0; p < hw; ++p) yo[p] = xi[p] * s;
    });
}

void pixel_shuffle_into_nchw_f32(const float* t, int n, int cout, int s, int h, int w, float* y, int ytotal, int c0) {
    const int64_t OH = (int64_t)h * s, OW = (int64_t)w * s;
    parallel_for((int64_t)n * cout, [&](int64_t job) {
        const int b = (int)(job / cout), co = (int)(job % cout);
        float* yo = y + ((int64_t)b * ytotal + c0 + co) * OH * OW;
        for (int i = 0; i < s; ++i)
            for (int j = 0; j < s; ++j) {
                const float* tp = t + (((int64_t)b * cout + co) * s * s + i * s + j) * h * w;
                for (int oh = 0; oh < h; ++oh) {
                    float* yr = yo + (oh * s + i) * OW + j;
                    const float* tr = tp + (int64_t)oh * w;
                    for (int ow = 0; ow < w; ++ow) yr[(int64_t)ow * s] = tr[ow];
                }
            }
    });
}

// ---------------------------------------------------------------------------------------------
// Naive twins

void softmax_channels_nchw_f32_ref(float* x, int64_t n, int64_t c, int64_t hw) {
    for (int64_t b = 0; b < n; ++b)
        for (int64_t p = 0; p < hw; ++p) {
            float* v = x + b * c * hw + p;
            float mx = v[0];
            for (int64_t k = 1; k < c; ++k) mx = std::max(mx, v[k * hw]);
            float sum = 0.f;
            for (int64_t k = 0; k < c; ++k) {
                v[k * hw] = std::exp(v[k * hw] - mx);
                sum += v[k * hw];
            }
            const float inv = 1.f / sum;
            for (int64_t k = 0; k < c; ++k) v[k * hw] *= inv;
        }
}

void se_gate_nchw_f32_ref(const float* x, const float* g, int64_t n, int64_t c, int64_t hw, float* y) {
    for (int64_t j = 0; j < n * c; ++j)
        for (int64_t p = 0; p < hw; ++p) y[j * hw + p] = x[j * hw + p] * (1.f / (1.f + std::exp(-g[j])));
}

void pixel_shuffle_into_nchw_f32_ref(const float* t, int n, int cout, int s, int h, int w, float* y, int ytotal,
                                     int c0) {
    const int64_t OH = (int64_t)h * s, OW = (int64_t)w * s;
    for (int b = 0; b < n; ++b)
        for (int co = 0; co < cout; ++co)
            for (int64_t oy = 0; oy < OH; ++oy)
                for (int64_t ox = 0; ox < OW; ++ox) {
                    const int64_t i = oy % s, j = ox % s;
                    const int64_t src = (((int64_t)b * cout + co) * s * s + i * s + j) * h * w + (oy / s) * w + ox / s;
                    y[(((int64_t)b * ytotal + c0 + co) * OH + oy) * OW + ox] = t[src];
                }
}

}  // namespace p3d
