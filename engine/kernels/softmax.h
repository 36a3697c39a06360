#pragma once
// Numerically stable softmax over the last dim, float32.
//   z[r,j] = x[r,j] + add[r % add_rows, j]   (add: optional additive mask, -inf = masked)
//   y[r,j] = exp(z[r,j] - max_j z[r,:]) / sum_j exp(z[r,j] - max_j z[r,:])
// A row whose entries are all -inf gives all zeros (PyTorch gives NaN; docs/attention.md).
// y may alias x. One row per work item: bit-identical for any thread count.
#include <cstdint>

namespace p3d {

void softmax_rows_f32(int64_t rows, int64_t n, const float* x, const float* add, int64_t add_rows, float* y);
void softmax_rows_f32_ref(int64_t rows, int64_t n, const float* x, const float* add, int64_t add_rows, float* y);

// exp(x) for a contiguous array, the vectorised exp the softmax uses (max error ~2 ulp).
void exp_f32(int64_t n, const float* x, float* y);

// One row in place, serial (for use inside other kernels' parallel loops):
// v[j] = softmax(v)[j]; all -inf -> zeros.
void softmax_row_inplace_f32(int64_t n, float* v);

}  // namespace p3d
