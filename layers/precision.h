#pragma once
// The one place that turns a Precision (engine/pack_options.h) into a packed-weights flavour for
// the GEMM layers (Linear, Conv2d), and the check that this build and CPU can run it.
#include <cstdint>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/gemm.h"
#include "engine/pack_options.h"

namespace p3d {

// Throws UnsupportedError (one line: the precision, what is missing, what runs here) when `p`
// cannot run: bf16 needs the AVX-512 kernels and AVX512-BF16; fp16fma needs an armv8.2 build
// (P3D_HAVE_GEMM_F16, engine/kernels/gemm_f16_neon.h). fp32 and fp16 run everywhere.
void check_precision(Precision p);

// B [K, N] (trans_b: given as [N, K]) packed for gemm_f32_packed in precision `p`: fp32 panels,
// fp16 panels (gemm_pack_b_f16) or bf16 pairs (gemm_pack_b_bf16; checks check_precision).
// fp16fma is not a gemm_f32_packed flavour (Linear packs gemm_pack_b_h itself): throws.
PackedB pack_gemm_weights(Precision p, int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b);

// The precision conv2d_pack gets for a Conv2d of geometry g in precision `p`: bf16 stays bf16 where
// conv2d_bf16_pays (the stem and thin kxk convs run their faster fp32 path; Winograd convs keep
// fp32, conv2d.h); fp16 weight storage is Linear-only, so fp32; fp16fma
// packs fp32 panels too (Winograd and small-cout convs), and Conv2d adds fp16 panels for the
// others (layers/conv.h).
inline Precision conv_precision(Precision p, const Conv2dGeom& g) {
    return p == Precision::bf16 && conv2d_bf16_pays(g) ? Precision::bf16 : Precision::fp32;
}

}  // namespace p3d
