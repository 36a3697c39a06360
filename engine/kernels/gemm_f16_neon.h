#pragma once
// fp16 FMA GEMM with fp32 accumulation (aarch64 with FEAT_FP16, i.e. P3D_ARCH=armv8.2):
//   C[m,n] = act(bias[n] + sum_c float(H_c[m,n])),  H_c[m,n] = sum_{k in chunk c} a16[m,k] b16[k,n]
// a16 = A rounded to fp16 (nearest even; |a| > 65504 becomes inf), b16 = B as gemm_pack_b_f16
// stores it (nearest even, fp16 subnormals as zero). H_c is accumulated in fp16 (FMLA .8h: one
// rounding per k step) over chunks of `chunk` consecutive k (chunk c = k in [c*chunk, (c+1)*chunk)),
// and each chunk sum is widened and added into fp32, in increasing c. docs/arm.md "fp16 FMA"
// (why not FMLAL, the chunk length and the measured error).
//
// Exists only where the compiler targets FEAT_FP16 vector arithmetic: P3D_HAVE_GEMM_F16 is defined
// then, and layers must guard every use with `#ifdef P3D_HAVE_GEMM_F16` (an armv8 or x86-64 build
// has no such function: calling it is a compile error, not a run-time surprise). The armv8.2
// build's start-up check (engine/cpu_features.cpp) already refuses a core without FP16.
#include <cstdint>

#include "engine/kernels/act.h"
#include "engine/tensor.h"

#if defined(__aarch64__) && defined(__ARM_FEATURE_FP16_VECTOR_ARITHMETIC)
#define P3D_HAVE_GEMM_F16 1

namespace p3d {

// fp16 chunk length of gemm_f16_packed: the longest whose measured worst relative error stays
// below 1e-3 (2.3-2.7x the fp16-input floor); 32 doubles it, 8 gains <= 20 % at twice the chunk-end
// cost (docs/arm.md table; tests/test_gemm_f16_arm.cpp).
inline constexpr int kGemmF16Chunk = 16;

// B [K, N] (or, with trans_b, B^T given as [N, K]) as fp16 panels of 8 columns: panel p holds
// columns [8p, 8p+8) as [K][8] fp16 bit patterns (zero-padded), panels K*8 values apart.
struct PackedBH {
    int64_t K = 0, N = 0;
    Tensor panels;  // ceil(N/8) * K * 8 uint16_t values in float storage
    const uint16_t* bits() const { return reinterpret_cast<const uint16_t*>(panels.data()); }
};
PackedBH gemm_pack_b_h(int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b);

// C [M, N] (row stride ldc) from A [M, K] (row stride lda >= K, fp32, converted to fp16 per tile)
// and the packed weights: the epilogue of gemm_f32_packed (bias per column or null, then act).
// Any thread count gives the same bits; no heap allocation (fixed thread-local tile buffers).
void gemm_f16_packed(int64_t M, const float* A, int64_t lda, const PackedBH& B, const float* bias,
                     Act act, float* C, int64_t ldc);
// The same with another chunk length (1 <= chunk <= 512), for measuring the error.
void gemm_f16_packed_chunk(int64_t M, const float* A, int64_t lda, const PackedBH& B, const float* bias,
                           Act act, float* C, int64_t ldc, int chunk);

// Naive twin: scalar _Float16 arithmetic (FMADD h, FCVT) in the same order, element by element.
void gemm_f16_packed_plain(int64_t M, const float* A, int64_t lda, const PackedBH& B, const float* bias,
                           Act act, float* C, int64_t ldc, int chunk = kGemmF16Chunk);

}  // namespace p3d
#endif
