// Baseline implementation: correct and threaded over rows; the fast-kernel work replaces the
// internals behind the same functions.
#include "engine/kernels/gemm.h"

#include <cstring>

#include "engine/parallel.h"

namespace p3d {

PackedB gemm_pack_b(int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b) {
    PackedB p;
    p.K = K;
    p.N = N;
    p.panels = Tensor::empty({K, N});  // plain row-major [K, N]
    float* d = p.panels.data();
    for (int64_t k = 0; k < K; ++k)
        for (int64_t n = 0; n < N; ++n) d[k * N + n] = trans_b ? B[n * ldb + k] : B[k * ldb + n];
    return p;
}

void gemm_f32_packed(int64_t M, const float* A, int64_t lda, const PackedB& B, const float* bias,
                     Act act, float* C, int64_t ldc) {
    const int64_t N = B.N, K = B.K;
    const float* b = B.panels.data();
    parallel_for(M, [&](int64_t m) {
        float* c = C + m * ldc;
        for (int64_t n = 0; n < N; ++n) c[n] = bias ? bias[n] : 0.f;
        const float* a = A + m * lda;
        for (int64_t k = 0; k < K; ++k) {
            const float av = a[k];
            const float* br = b + k * N;
            for (int64_t n = 0; n < N; ++n) c[n] += av * br[n];
        }
        if (act != Act::none)
            for (int64_t n = 0; n < N; ++n) c[n] = apply_act(c[n], act);
    });
}

void gemm_f32(int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, bool trans_a,
              const float* B, int64_t ldb, bool trans_b, float beta, float* C, int64_t ldc) {
    parallel_for(M, [&](int64_t m) {
        float* c = C + m * ldc;
        for (int64_t n = 0; n < N; ++n) c[n] = beta == 0.f ? 0.f : beta * c[n];
        for (int64_t k = 0; k < K; ++k) {
            const float av = trans_a ? A[k * lda + m] : A[m * lda + k];
            if (trans_b) {
                for (int64_t n = 0; n < N; ++n) c[n] += av * B[n * ldb + k];
            } else {
                const float* br = B + k * ldb;
                for (int64_t n = 0; n < N; ++n) c[n] += av * br[n];
            }
        }
    });
}

void gemm_f32_ref(int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, bool trans_a,
                  const float* B, int64_t ldb, bool trans_b, float beta, float* C, int64_t ldc) {
    for (int64_t m = 0; m < M; ++m)
        for (int64_t n = 0; n < N; ++n) {
            double s = 0;
            for (int64_t k = 0; k < K; ++k)
                s += (double)(trans_a ? A[k * lda + m] : A[m * lda + k]) *
                     (double)(trans_b ? B[n * ldb + k] : B[k * ldb + n]);
            C[m * ldc + n] = (float)(s + (beta == 0.f ? 0.0 : (double)beta * C[m * ldc + n]));
        }
}

}  // namespace p3d
