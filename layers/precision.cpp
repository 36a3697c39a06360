#include "layers/precision.h"

#include "engine/check.h"
#include "engine/cpu_features.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/gemm_f16_neon.h"

namespace p3d {

void check_precision(Precision p) {
    if (p == Precision::fp16fma) {
#ifndef P3D_HAVE_GEMM_F16
        throw UnsupportedError(detail::cat(
            "precision fp16fma needs fp16 vector arithmetic (FEAT_FP16: an aarch64 P3D_ARCH=armv8.2 build); this build is P3D_ARCH=",
            build_arch(), "; use --precision fp32 or fp16"));
#endif
        return;
    }
    if (p != Precision::bf16 || gemm_bf16_available()) return;
    const bool vec512 = resolve_isa(KernelIsa::best) == KernelIsa::avx512;
    throw UnsupportedError(detail::cat(
        "precision bf16 needs AVX512-BF16 and the AVX-512 kernels; ",
        vec512 ? "this CPU lacks AVX512-BF16" : "the kernels that run here are ", vec512 ? "" : isa_name(KernelIsa::best),
        " (P3D_ARCH=", build_arch(), "); use --precision fp32 or fp16"));
}

PackedB pack_gemm_weights(Precision p, int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b) {
    switch (p) {
        case Precision::bf16: check_precision(p); return gemm_pack_b_bf16(K, N, B, ldb, trans_b);
        case Precision::fp16: return gemm_pack_b_f16(K, N, B, ldb, trans_b);
        case Precision::fp16fma: P3D_CHECK(false, "pack_gemm_weights: fp16fma panels are gemm_pack_b_h's (Linear)"); return {};
        default: return gemm_pack_b(K, N, B, ldb, trans_b);
    }
}

}  // namespace p3d
