#pragma once
// The fp16 FMA register tile shared by gemm_f16_packed (gemm_f16_neon.cpp) and the conv variant
// (conv2d_f16_neon.cpp); FEAT_FP16 targets only (included under P3D_HAVE_GEMM_F16):
//   lo/hi[i][j] += sum_c float(H_c[i][j]),  H_c[i][j] = sum_{k in chunk c} a[k][i] b[k][j]  (fp16 FMLA)
// a: [kc][8] fp16 (the 8 rows of one k step together), b: [kc][8] fp16 (8 columns). 8 fp16 chunk
// accumulators + 16 fp32 totals + the B row and the A column: 26 of the 32 vector registers.
#include <arm_fp16.h>
#include <arm_neon.h>

#include <algorithm>
#include <cstdint>
#include <utility>

#include "engine/simd.h"

namespace p3d::gkh {

constexpr int MR = 8, NR = 8;

// gemm_pack_b_f16's stored value of a weight: nearest even, fp16 subnormals as (signed) zero.
inline uint16_t weight_bits(float b) {
    const uint16_t h = simd::float_to_half(b);
    return (h & 0x7c00u) == 0 ? (uint16_t)(h & 0x8000u) : h;
}

// Chunks start at multiples of `chunk` from k = 0 (the callers' k-blocks start at multiples of it).
template <int... I>
inline void tile_seq(int kc, int chunk, const float16_t* __restrict a, const float16_t* __restrict b, float32x4_t* lo,
                     float32x4_t* hi, std::integer_sequence<int, I...>) {
    for (int k0 = 0; k0 < kc; k0 += chunk) {
        const int k1 = std::min(kc, k0 + chunk);
        float16x8_t h[MR];
        ((h[I] = vdupq_n_f16((float16_t)0.f)), ...);
        for (int k = k0; k < k1; ++k) {
            const float16x8_t bv = vld1q_f16(b + k * NR), av = vld1q_f16(a + k * MR);
            ((h[I] = vfmaq_laneq_f16(h[I], bv, av, I)), ...);
        }
        ((lo[I] = vaddq_f32(lo[I], vcvt_f32_f16(vget_low_f16(h[I])))), ...);
        ((hi[I] = vaddq_f32(hi[I], vcvt_high_f32_f16(h[I]))), ...);
    }
}
inline void tile(int kc, int chunk, const float16_t* a, const float16_t* b, float32x4_t* lo, float32x4_t* hi) {
    tile_seq(kc, chunk, a, b, lo, hi, std::make_integer_sequence<int, MR>{});
}

}  // namespace p3d::gkh
