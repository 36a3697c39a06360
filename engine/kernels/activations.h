#pragma once
// Elementwise activations, float32, contiguous arrays; y may alias x.
#include <cstdint>

namespace p3d {

// y = max(x, 0); NaN stays NaN (as torch.relu)
void relu_f32(int64_t n, const float* x, float* y);
void relu_f32_ref(int64_t n, const float* x, float* y);
// y = 0.5 x (1 + erf(x / sqrt 2))   (exact GELU, PyTorch's default approximate='none')
void gelu_f32(int64_t n, const float* x, float* y);
void gelu_f32_ref(int64_t n, const float* x, float* y);

}  // namespace p3d
