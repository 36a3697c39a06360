#pragma once
// Element-wise kernels and channel concatenation, float32 (relu_f32 lives in activations.h).
//   add:    y[i] = act(a[i] + b[i])      (the ReLU keeps NaN, as torch.relu)
//   concat: y[n, c_off(k) + c, :] = x_k[n, c, :]   (NCHW, along the channel dim)
#include <cstdint>

#include "engine/kernels/act.h"

namespace p3d {

// SIMD over the flat range, threaded in fixed-size chunks (results do not depend on threads).
void add_f32(int64_t n, const float* a, const float* b, Act act, float* y);
// k inputs x_k [N, cs[k], HW] -> y [N, sum cs, HW]; threaded over (n, k) copies.
void concat_channels_nchw_f32(int64_t n, int64_t hw, int k, const float* const* xs, const int64_t* cs, float* y);

// Naive twins (test oracles).
void add_f32_ref(int64_t n, const float* a, const float* b, Act act, float* y);
void concat_channels_nchw_f32_ref(int64_t n, int64_t hw, int k, const float* const* xs, const int64_t* cs, float* y);

}  // namespace p3d
