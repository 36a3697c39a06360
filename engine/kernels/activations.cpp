// ReLU and exact GELU. GELU keeps std::erf (no polynomial substitute): it must match PyTorch's
// erf-based nn.GELU to float rounding, and it is not on a hot path of these models.
#include "engine/kernels/activations.h"

#include <cmath>

#include "engine/parallel.h"
#include "engine/simd.h"

namespace p3d {

void relu_f32(int64_t n, const float* x, float* y) {
    using simd::Vec;
    parallel_for_range(n, 1 << 14, [&](int64_t b, int64_t e) {
        const Vec z = Vec::zero();
        int64_t i = b;
        // max(0, x): x86 max returns its second operand when either is NaN, so NaN is kept (torch.relu)
        for (; i + Vec::W <= e; i += Vec::W) max(z, Vec::load(x + i)).store(y + i);
        for (; i < e; ++i) y[i] = (x[i] > 0.f || x[i] != x[i]) ? x[i] : 0.f;
    });
}

void relu_f32_ref(int64_t n, const float* x, float* y) {
    for (int64_t i = 0; i < n; ++i) y[i] = (x[i] > 0.f || std::isnan(x[i])) ? x[i] : 0.f;
}

void gelu_f32(int64_t n, const float* x, float* y) {
    parallel_for_range(n, 1 << 12, [&](int64_t b, int64_t e) {
        for (int64_t i = b; i < e; ++i) y[i] = 0.5f * x[i] * (1.f + std::erf(x[i] * 0.70710678118654752f));
    });
}

void gelu_f32_ref(int64_t n, const float* x, float* y) {
    for (int64_t i = 0; i < n; ++i) y[i] = (float)(0.5 * (double)x[i] * (1.0 + std::erf((double)x[i] / std::sqrt(2.0))));
}

}  // namespace p3d
