// fp16 FMA GEMM with fp32 accumulation (gemm_f16_neon.h). Compiled only for FEAT_FP16 targets.
//   C[m,n] = act(bias[n] + sum_c float(sum_{k in chunk c} a16[m,k] b16[k,n]))   (fp16 chunk sums)
// Register tile: 8 rows x 8 columns = 8 fp16 chunk accumulators (one .8h vector per row) + 16 fp32
// totals (two .4s per row) + the B row and the A column: 26 of the 32 vector registers. A k step
// is 2 loads (8 B values, the A panel's 8 rows) and 8 FMLA by element (64 multiply-adds); a chunk
// ends with 16 FCVTL + 16 FADD into the totals.
#include "engine/kernels/gemm_f16_neon.h"

#if defined(P3D_HAVE_GEMM_F16)
#include <arm_fp16.h>
#include <arm_neon.h>

#include <algorithm>
#include <cstring>
#include <utility>

#include "engine/check.h"
#include "engine/parallel.h"
#include "engine/kernels/gemm_f16_tile.h"
#include "engine/simd.h"

namespace p3d {
namespace {

using gkh::MR;
using gkh::NR;
constexpr int KB = 512;  // k-block: the A panel of one block is 8 KB of fp16 (thread-local)

using gkh::weight_bits;

// Rows [m, m+mr) x k [k0, k0+kc) of A as an fp16 [kc][MR] panel (FCVT, nearest even; rows past mr 0).
void pack_a(const float* A, int64_t lda, int64_t m, int mr, int64_t k0, int kc, float16_t* dst) {
    for (int k = 0; k < kc; ++k) {
        float16_t* d = dst + k * MR;
        for (int i = 0; i < mr; ++i) d[i] = (float16_t)A[(m + i) * lda + k0 + k];
        for (int i = mr; i < MR; ++i) d[i] = (float16_t)0.f;
    }
}

// x -> act(x + bias), the epilogue of gemm_f32_packed (ReLU as VecNeon::max: x > 0 ? x : 0).
inline float32x4_t epilogue(float32x4_t x, const float* bias, Act act) {
    if (bias) x = vaddq_f32(x, vld1q_f32(bias));
    if (act == Act::relu) x = vbslq_f32(vcgtq_f32(x, vdupq_n_f32(0.f)), x, vdupq_n_f32(0.f));
    return x;
}

// One job: C[m0:m1, n0:n1], all of K in k-blocks of kcb (a multiple of chunk).
void job(int64_t m0, int64_t m1, int64_t n0, int64_t n1, const float* A, int64_t lda, const PackedBH& B,
         const float* bias, Act act, float* C, int64_t ldc, int chunk, int kcb) {
    alignas(16) thread_local float16_t apanel[KB * MR];
    const int64_t K = B.K;
    const float16_t* bits = reinterpret_cast<const float16_t*>(B.bits());
    for (int64_t m = m0; m < m1; m += MR) {
        const int mr = (int)std::min<int64_t>(MR, m1 - m);
        for (int64_t k0 = 0; k0 < std::max<int64_t>(K, 1); k0 += kcb) {
            const int kc = (int)std::clamp<int64_t>(K - k0, 0, kcb);
            const bool first = k0 == 0, last = k0 + kcb >= K;
            pack_a(A, lda, m, mr, k0, kc, apanel);
            for (int64_t n = n0; n < n1; n += NR) {
                const int nv = (int)std::min<int64_t>(NR, n1 - n);
                const bool full = mr == MR && nv == NR;
                float* c = C + m * ldc + n;
                alignas(16) float tmp[MR][NR];
                float32x4_t lo[MR], hi[MR];
                if (first) {
                    for (int i = 0; i < MR; ++i) lo[i] = hi[i] = vdupq_n_f32(0.f);
                } else if (full) {
                    for (int i = 0; i < MR; ++i) lo[i] = vld1q_f32(c + i * ldc), hi[i] = vld1q_f32(c + i * ldc + 4);
                } else {
                    std::memset(tmp, 0, sizeof tmp);
                    for (int i = 0; i < mr; ++i) std::memcpy(tmp[i], c + i * ldc, sizeof(float) * nv);
                    for (int i = 0; i < MR; ++i) lo[i] = vld1q_f32(tmp[i]), hi[i] = vld1q_f32(tmp[i] + 4);
                }
                gkh::tile(kc, chunk, apanel, bits + (n / NR) * K * NR + k0 * NR, lo, hi);
                if (last) {
                    float bb[NR] = {};
                    if (bias) std::memcpy(bb, bias + n, sizeof(float) * nv);
                    const float* bp = bias ? bb : nullptr;
                    for (int i = 0; i < MR; ++i) lo[i] = epilogue(lo[i], bp, act), hi[i] = epilogue(hi[i], bp ? bp + 4 : nullptr, act);
                }
                if (full) {
                    for (int i = 0; i < MR; ++i) vst1q_f32(c + i * ldc, lo[i]), vst1q_f32(c + i * ldc + 4, hi[i]);
                } else {
                    for (int i = 0; i < MR; ++i) vst1q_f32(tmp[i], lo[i]), vst1q_f32(tmp[i] + 4, hi[i]);
                    for (int i = 0; i < mr; ++i) std::memcpy(c + i * ldc, tmp[i], sizeof(float) * nv);
                }
            }
        }
    }
}

}  // namespace

PackedBH gemm_pack_b_h(int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b) {
    P3D_CHECK(K >= 0 && N >= 0, "gemm_pack_b_h: bad shape ", K, "x", N);
    PackedBH p;
    p.K = K, p.N = N;
    const int64_t np = (N + NR - 1) / NR, n = np * K * NR;
    p.panels = Tensor::empty({std::max<int64_t>((n + 1) / 2, 1)});
    uint16_t* d = reinterpret_cast<uint16_t*>(p.panels.data());
    for (int64_t q = 0; q < np; ++q)
        for (int64_t k = 0; k < K; ++k)
            for (int j = 0; j < NR; ++j) {
                const int64_t col = q * NR + j;
                d[(q * K + k) * NR + j] = col < N ? weight_bits(trans_b ? B[col * ldb + k] : B[k * ldb + col]) : 0;
            }
    if (n % 2) d[n] = 0;
    return p;
}

void gemm_f16_packed_chunk(int64_t M, const float* A, int64_t lda, const PackedBH& B, const float* bias, Act act,
                           float* C, int64_t ldc, int chunk) {
    P3D_CHECK(chunk >= 1 && chunk <= KB, "gemm_f16_packed: chunk ", chunk, " outside [1, ", KB, "]");
    const int64_t N = B.N;
    if (M <= 0 || N <= 0) return;
    const int kcb = KB / chunk * chunk;
    // Job grid: 64 x 128 blocks, halved (columns first) until every thread has a few jobs.
    int64_t mb = MR * 8, nb = NR * 16;
    const int64_t want = 4 * (int64_t)num_threads();
    auto jobs = [&] { return ((M + mb - 1) / mb) * ((N + nb - 1) / nb); };
    while (jobs() < want && (mb > MR || nb > NR)) {
        if (nb > NR && (nb >= mb || mb <= MR)) nb = std::max<int64_t>(NR, nb / 2 / NR * NR);
        else mb = std::max<int64_t>(MR, mb / 2 / MR * MR);
    }
    const int64_t jn = (N + nb - 1) / nb;
    parallel_for_dynamic(((M + mb - 1) / mb) * jn, [&](int64_t j) {
        const int64_t m0 = (j / jn) * mb, n0 = (j % jn) * nb;
        job(m0, std::min(M, m0 + mb), n0, std::min(N, n0 + nb), A, lda, B, bias, act, C, ldc, chunk, kcb);
    });
}

void gemm_f16_packed(int64_t M, const float* A, int64_t lda, const PackedBH& B, const float* bias, Act act, float* C,
                     int64_t ldc) {
    gemm_f16_packed_chunk(M, A, lda, B, bias, act, C, ldc, kGemmF16Chunk);
}

void gemm_f16_packed_plain(int64_t M, const float* A, int64_t lda, const PackedBH& B, const float* bias, Act act,
                           float* C, int64_t ldc, int chunk) {
    P3D_CHECK(chunk >= 1, "gemm_f16_packed_plain: chunk ", chunk);
    const int64_t K = B.K;
    const float16_t* bits = reinterpret_cast<const float16_t*>(B.bits());
    for (int64_t m = 0; m < M; ++m)
        for (int64_t n = 0; n < B.N; ++n) {
            const float16_t* bc = bits + (n / NR) * K * NR + n % NR;
            float acc = 0.f;
            for (int64_t k0 = 0; k0 < K; k0 += chunk) {
                float16_t h = (float16_t)0.f;
                for (int64_t k = k0; k < std::min(K, k0 + chunk); ++k)
                    h = vfmah_f16(h, (float16_t)A[m * lda + k], bc[k * NR]);  // h + a*b, one rounding
                acc += (float)h;
            }
            if (bias) acc += bias[n];
            C[m * ldc + n] = apply_act(acc, act);
        }
}

}  // namespace p3d
#endif
