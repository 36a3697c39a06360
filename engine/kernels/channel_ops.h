#pragma once
// Per-channel NCHW kernels: softmax over channels, SE gate, pixel shuffle. Each has a plain
// `_ref` twin (one loop nest, no blocking, no threads) that the tests compare it with.
#include <cstdint>

namespace p3d {

// Softmax over the channel axis of [N, C, H, W] (per pixel, max-subtracted), in place.
void softmax_channels_nchw_f32(float* x, int64_t n, int64_t c, int64_t hw);
// x[n, c, :] *= sigmoid(g[n, c]) into y (the SE gate), x/y [N, C, HW], g [N, C].
void se_gate_nchw_f32(const float* x, const float* g, int64_t n, int64_t c, int64_t hw, float* y);

// Naive twins.
void softmax_channels_nchw_f32_ref(float* x, int64_t n, int64_t c, int64_t hw);
void se_gate_nchw_f32_ref(const float* x, const float* g, int64_t n, int64_t c, int64_t hw, float* y);

// Pixel shuffle: y[n, c0 + co, oh*s + i, ow*s + j] = t[n, (co*s + i)*s + j, oh, ow]
void pixel_shuffle_into_nchw_f32(const float* t, int n, int cout, int s, int h, int w, float* y, int ytotal, int c0);

void pixel_shuffle_into_nchw_f32_ref(const float* t, int n, int cout, int s, int h, int w, float* y, int ytotal,
                                     int c0);

}  // namespace p3d
