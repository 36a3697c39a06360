#pragma once
// bf16 GEMM with fp32 accumulation (opt-in reduced precision, docs/precision.md):
//   C[m,n] = act(bias[n] + sum_k bf16(A[m,k]) bf16(B[k,n]))
// bf16(x): fp32 rounded to bfloat16 (8-bit significand) as VCVTNE2PS2BF16 does it: round to
// nearest even; NaN -> quiet NaN (sign and top payload kept); fp32 denormals -> signed zero; a
// value that rounds past the largest bf16 -> infinity.
// The sum runs over k pairs (2p, 2p+1) in increasing p (an odd K pads the last pair with +0), and
// each pair updates the fp32 accumulator as one VDPBF16PS lane does (bf16_dot2):
//   acc = ftz(fma(a[2p+1], b[2p+1], daz(acc)));  acc = ftz(fma(a[2p], b[2p], acc))
// (round to nearest even, denormal inputs read as zero, denormal results flushed to zero; MXCSR is
// not consulted). The products of two bf16 are exact in fp32, so each step rounds once.
// Fast path: AVX512-BF16 (vdpbf16ps), a 14x32 register tile like the fp32 AVX-512 kernel,
// B (weights) rounded and packed once in the instruction's pair-interleaved layout, A converted
// to bf16 pairs per tile. Only the AVX-512 kernel build has it (the x86-64-v4 build flags do not
// include AVX512-BF16: the kernels carry their own target attribute) and only a CPU with
// AVX512-BF16 runs it: gemm_bf16_available(). Plain twin: gemm_bf16_ref (bit-identical, tested).
// AMX tiles are not used.
#include <cstdint>

#include "engine/kernels/act.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/gemm_kernel.h"

namespace p3d {

// Whether this build's kernels and this CPU run the bf16 path (the kernel family that runs is
// AVX-512, and the CPU has AVX512-BF16). In the dispatch build: the avx512 table only.
bool gemm_bf16_available();

// The bf16 bit pattern of bf16(x) (see above), and a bf16 pattern read as fp32 (exact).
uint16_t bf16_bits(float x);
inline float bf16_to_f32(uint16_t h) {
    const uint32_t u = (uint32_t)h << 16;
    float f;
    __builtin_memcpy(&f, &u, 4);
    return f;
}
inline float bf16_round(float x) { return bf16_to_f32(bf16_bits(x)); }
// One VDPBF16PS lane: acc + a1*b1, then + a0*b0 (see above).
float bf16_dot2(float acc, uint16_t a0, uint16_t a1, uint16_t b0, uint16_t b1);

// B [K, N] (trans_b: given as [N, K]) rounded to bf16 and packed for the kernel (PackedB::bf16):
// per K-block (gemm_bf16_kblock), per 32-column panel: [ceil(kc/2)][32] 32-bit pairs (low half
// row 2p, high half row 2p+1; zero-padded columns and pair). Needs gemm_bf16_available().
PackedB gemm_pack_b_bf16(int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b);
// K-block length of the bf16 paths: gk::kblock rounded up to even, so every block starts at a
// pair boundary and the pairs are the global (2p, 2p+1).
int gemm_bf16_kblock(int64_t K);

// gemm_f32_packed for a bf16 PackedB (gemm_f32_packed forwards here): threads over the same job
// grid; each C element is produced by one thread in a fixed order (thread-count independent).
void gemm_bf16_packed(int64_t M, const float* A, int64_t lda, const PackedB& B, const float* bias, Act act,
                      float* C, int64_t ldc);

// gemm_bf16_packed with C as bf16 bits: C[m, n] = bf16_bits(gemm_bf16_packed's C[m, n]), straight
// from the kernel's registers (no fp32 C). Needs gemm_bf16_b16_fits(B): B in bf16, one K-block.
bool gemm_bf16_b16_fits(const PackedB& B);
void gemm_bf16_packed_b16(int64_t M, const float* A, int64_t lda, const PackedB& B, const float* bias, Act act,
                          uint16_t* C, int64_t ldc);

// A transformer FFN block in bf16, one thread: y[M, down.N] = down(act_u(x up + bu)) with the
// hidden rows kept as bf16 pairs in `scratch` (ffn_bf16_scratch words): each hidden 14x32 tile
// leaves the kernel's registers (bias, act) rounded to bf16 as gemm_bf16_packed rounds its A
// (ukernel_b16), and feeds `down` without an fp32 copy or a conversion per job. Bit-identical to
// gemm_bf16_packed(x, up) then gemm_bf16_packed(hidden, down). Needs ffn_bf16_fits(up, down).
bool ffn_bf16_fits(const PackedB& up, const PackedB& down);
int64_t ffn_bf16_scratch(int64_t M, const PackedB& up);
void ffn_bf16_rows(int64_t M, const float* x, int64_t ldx, const PackedB& up, const float* bu, Act au,
                   const PackedB& down, const float* bd, Act ad, float* y, int64_t ldy, uint32_t* scratch);

// Naive twin: the same values from the fp32 operands (rounded here), pair by pair with bf16_dot2,
// then + bias[n] (fp32) and act.
void gemm_bf16_ref(int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, const float* B, int64_t ldb,
                   bool trans_b, const float* bias, Act act, float* C, int64_t ldc);

namespace gkb {
// The register tile of the bf16 kernel and its entry point, for the conv paths (conv2d_bf16.cpp).
constexpr int MR = 14, NR = 32;
// acc[mr x NR] (+)= A pairs x B pairs over kp pairs: A row i's pair p at a[i*lda + p] (32-bit
// bf16 pairs), B's pair p at b + p*NR (a packed [kp][NR] panel); C rows ldc apart; nvalid columns
// exist. first: start from 0 (else from C); last: apply e (bias_m, bias_n, res, act; no beta).
// pw: a prefetch stream advanced one line per k pair (after its delay), as the fp32 kernel's; or null.
void ukernel(int mr, int kp, const uint32_t* a, int64_t lda, const uint32_t* b, float* c, int64_t ldc, int nvalid,
             bool first, bool last, const gk::Epi& e, int64_t m0, int64_t n0, gk::PfWalk* pw = nullptr);
// ukernel with first = last = true whose tile leaves as bf16 bits: c[i*ldc + j] = bf16_bits of
// what ukernel would store there (no fp32 copy; the conversion convert_rows would do).
void ukernel_b16(int mr, int kp, const uint32_t* a, int64_t lda, const uint32_t* b, uint16_t* c, int64_t ldc,
                 int nvalid, const gk::Epi& e, int64_t m0, int64_t n0);
// Converts rows [0, rows) x cols [0, kc) of a row-major fp32 A (row stride lda) into bf16 pairs,
// row i at dst + i*ldd, ceil(kc/2) pairs (an odd kc pads with +0).
void convert_rows(const float* A, int64_t lda, int rows, int kc, uint32_t* dst, int64_t ldd);
// Packs rows [k0, k0+kc) x columns [n0, n0+nb) of a row-major fp32 X (row stride ldx) into
// ceil(nb/NR) B-pair panels [ceil(kc/2)][NR], panel stride ceil(kc/2)*NR (zero-padded).
void pack_b_pairs(const float* X, int64_t ldx, int64_t n0, int nb, int kc, uint32_t* dst);
}  // namespace gkb

}  // namespace p3d
