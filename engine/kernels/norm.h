#pragma once
// Normalisation kernels, float32. Statistics use a fixed summation order (per row / per group,
// one thread each), so results are identical for any thread count. y may alias x.
#include <cstdint>

namespace p3d {

// LayerNorm over the last dim, optionally of (x + residual) (post-norm blocks: norm(x + f(x))):
//   z = x[r,:] (+ res[r,:]);  y[r,i] = (z[i] - mean(z)) / sqrt(var(z) + eps) * gamma[i] + beta[i]
// var is biased (divides by d) as in PyTorch. x, res, y [rows, d]; gamma/beta [d] or null (1 / 0).
void layernorm_rows_f32(int64_t rows, int64_t d, const float* x, const float* res, const float* gamma,
                        const float* beta, float eps, float* y);
void layernorm_rows_f32_ref(int64_t rows, int64_t d, const float* x, const float* res, const float* gamma,
                            const float* beta, float eps, float* y);

// GroupNorm: channels split into `groups` contiguous groups; statistics over (C/groups) x hw.
//   y[n,c,s] = (x[n,c,s] - mean_{n,g(c)}) / sqrt(var_{n,g(c)} + eps) * gamma[c] + beta[c]
// x, y [n, c, hw]; gamma/beta [c] or null (no affine).
void groupnorm_nchw_f32(int64_t n, int64_t c, int64_t hw, int64_t groups, const float* x, const float* gamma,
                        const float* beta, float eps, float* y);
void groupnorm_nchw_f32_ref(int64_t n, int64_t c, int64_t hw, int64_t groups, const float* x,
                            const float* gamma, const float* beta, float eps, float* y);

}  // namespace p3d
