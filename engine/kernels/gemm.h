#pragma once
// Row-major single-precision matrix products.
//   gemm_f32:        C[m,n] = beta*C[m,n] + sum_k A[m,k] B[k,n]   (op(A), op(B) optionally transposed)
//   gemm_f32_packed: C[m,n] = act(bias[n] + sum_k A[m,k] B[k,n]) with B packed once (weights).
// Each C element is produced by one thread with a k-order that does not depend on the thread count.
#include <cstdint>

#include "engine/kernels/act.h"
#include "engine/tensor.h"

namespace p3d {

// B [K, N] (or, with trans_b, B^T given as [N, K]) packed into the micro-kernel's panel layout.
struct PackedB {
    int64_t K = 0, N = 0;
    Tensor panels;  // layout private to gemm.cpp
};
PackedB gemm_pack_b(int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b);

void gemm_f32_packed(int64_t M, const float* A, int64_t lda, const PackedB& B, const float* bias,
                     Act act, float* C, int64_t ldc);

void gemm_f32(int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, bool trans_a,
              const float* B, int64_t ldb, bool trans_b, float beta, float* C, int64_t ldc);

// Naive twins (test oracles).
void gemm_f32_ref(int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, bool trans_a,
                  const float* B, int64_t ldb, bool trans_b, float beta, float* C, int64_t ldc);

}  // namespace p3d
