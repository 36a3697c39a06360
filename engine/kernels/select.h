#pragma once
// Row-wise selection and layout kernels: top-k, row max, 2D transpose. Each has a naive twin.
#include <cstdint>

namespace p3d {

// Indices of the k largest of x[0..n) in descending order; ties go to the lower index.
// idx [k] out; scratch [n] int32.
void topk_desc_f32(int64_t n, const float* x, int64_t k, int32_t* idx, int32_t* scratch);
// Naive twin (full selection by repeated scans), test oracle.
void topk_desc_f32_ref(int64_t n, const float* x, int64_t k, int32_t* idx);

// out[r] = max_c x[r, c]; x [rows, n].
void row_max_f32(int64_t rows, int64_t n, const float* x, float* out);

// dst[c, r] = src[r, c]: src [rows, cols] -> dst [cols, rows] (NCHW level <-> token rows).
void transpose_f32(int64_t rows, int64_t cols, const float* src, float* dst);

// Naive twins.
void row_max_f32_ref(int64_t rows, int64_t n, const float* x, float* out);
void transpose_f32_ref(int64_t rows, int64_t cols, const float* src, float* dst);

}  // namespace p3d
