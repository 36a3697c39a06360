#pragma once
// Load-time choices of how weights are kept: 3x3 convolution weights (docs/perf.md, "Memory")
// and the arithmetic precision of the GEMM layers (docs/precision.md).
namespace p3d {

enum class WinoWeights {
    per_call,  // direct panels only; each Winograd call rebuilds U = G g G^T from them into arena
               // scratch (one conv's U at a time): least memory, a few % slower on small maps
    stored,    // U kept (4x the 3x3 weights), no direct panels for the convs that take Winograd:
               // fastest; such a model cannot run `exact`
    both,      // U and the direct panels (benchmarks and tests that compare the two paths)
    none,      // no Winograd weights: the direct (exact) path only
};

// Weights and products of the GEMM layers (Linear; Conv2d's direct GEMM paths). Accumulation is
// fp32 in all (fp16fma: fp32 over fp16 chunk sums); everything else (norms, softmax, sampling,
// deformable convs) stays fp32.
enum class Precision {
    fp32,  // the default and the reference of record
    bf16,  // weights rounded to bf16 once at load, activations rounded when read by the kernel:
           // AVX512-BF16 (vdpbf16ps) only (gemm_bf16_available)
    fp16,  // weights stored as fp16 (half the bytes), widened to fp32 on load: every ISA
    fp16fma,  // Linear + GEMM convs in fp16 arithmetic (fp16 operands, fp16 chunk sums of 16 k
              // widened into fp32: gemm_f16_packed, conv2d_nchw_f16): P3D_ARCH=armv8.2 only
};
inline const char* precision_name(Precision p) {
    return p == Precision::bf16 ? "bf16" : p == Precision::fp16 ? "fp16" : p == Precision::fp16fma ? "fp16fma" : "fp32";
}

}  // namespace p3d
