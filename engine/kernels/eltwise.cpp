#include "engine/kernels/eltwise.h"

#include <cmath>
#include <cstring>

#include "engine/parallel.h"
#include "engine/simd.h"

namespace p3d {

using simd::Vec;
static constexpr int64_t kGrain = 1 << 14;  // elements per task: big enough to amortise a fork

// torch.relu keeps NaN; `v > 0` is false for NaN, so NaN takes the `v != v` branch. Written as a
// select so the compiler vectorises it.
static inline float relu_keep_nan(float v) { return (v > 0.f || v != v) ? v : 0.f; }

void add_f32(int64_t n, const float* a, const float* b, Act act, float* y) {
    parallel_for_range(n, kGrain, [&](int64_t lo, int64_t hi) {
        int64_t i = lo;
        for (; i + Vec::W <= hi; i += Vec::W) {
            Vec v = Vec::load(a + i) + Vec::load(b + i);
            v.store(y + i);
        }
        for (; i < hi; ++i) y[i] = a[i] + b[i];
        if (act == Act::relu)
            for (int64_t j = lo; j < hi; ++j) y[j] = relu_keep_nan(y[j]);
    });
}

void concat_channels_nchw_f32(int64_t n, int64_t hw, int k, const float* const* xs, const int64_t* cs, float* y) {
    int64_t ctot = 0;
    for (int j = 0; j < k; ++j) ctot += cs[j];
    parallel_for(n * k, [&](int64_t t) {
        const int64_t b = t / k;
        const int j = (int)(t % k);
        int64_t off = 0;
        for (int q = 0; q < j; ++q) off += cs[q];
        std::memcpy(y + (b * ctot + off) * hw, xs[j] + b * cs[j] * hw, sizeof(float) * (size_t)(cs[j] * hw));
    });
}

void add_f32_ref(int64_t n, const float* a, const float* b, Act act, float* y) {
    for (int64_t i = 0; i < n; ++i) {
        const float v = a[i] + b[i];
        y[i] = act == Act::relu && !std::isnan(v) && !(v > 0.f) ? 0.f : v;
    }
}

void concat_channels_nchw_f32_ref(int64_t n, int64_t hw, int k, const float* const* xs, const int64_t* cs, float* y) {
    int64_t ctot = 0;
    for (int j = 0; j < k; ++j) ctot += cs[j];
    for (int64_t b = 0; b < n; ++b) {
        int64_t off = 0;
        for (int j = 0; j < k; ++j) {
            for (int64_t c = 0; c < cs[j]; ++c)
                for (int64_t p = 0; p < hw; ++p) y[(b * ctot + off + c) * hw + p] = xs[j][(b * cs[j] + c) * hw + p];
            off += cs[j];
        }
    }
}

}  // namespace p3d
