#include "engine/kernels/select.h"

#include <algorithm>
#include <cmath>

#include "engine/parallel.h"

namespace p3d {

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

void row_max_f32_ref(int64_t rows, int64_t n, const float* x, float* out) {
    for (int64_t r = 0; r < rows; ++r) {
        float m = x[r * n];
        for (int64_t c = 1; c < n; ++c) m = std::max(m, x[r * n + c]);
        out[r] = m;
    }
}

void transpose_f32_ref(int64_t rows, int64_t cols, const float* src, float* dst) {
    for (int64_t r = 0; r < rows; ++r)
        for (int64_t c = 0; c < cols; ++c) dst[c * rows + r] = src[r * cols + c];
}

}  // namespace p3d
