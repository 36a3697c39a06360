#pragma once
// Row-major single-precision matrix products.
//   gemm_f32:        C[m,n] = beta*C[m,n] + sum_k A[m,k] B[k,n]   (op(A), op(B) optionally transposed)
//   gemm_f32_packed: C[m,n] = act(bias[n] + sum_k A[m,k] B[k,n]) with B packed once (weights).
// Each C element is produced by one thread with a k-order that does not depend on the thread count.
// Fast paths: packed, cache-blocked, register-tiled micro-kernels (engine/kernels/gemm_kernel.h)
// for AVX-512 (14x32), AVX2 (6x16), NEON (8x12) and scalar (4x4); `isa` picks one (tests run all of them).
#include <cstdint>

#include "engine/kernels/act.h"
#include "engine/kernels/gemm_kernel.h"
#include "engine/tensor.h"

namespace p3d {

// The ISA `best` resolves to in this build, and whether a given one is compiled in.
KernelIsa resolve_isa(KernelIsa isa);
bool isa_available(KernelIsa isa);
const char* isa_name(KernelIsa isa);

// B [K, N] (or, with trans_b, B^T given as [N, K]) packed into the micro-kernel's panel layout.
struct PackedB {
    int64_t K = 0, N = 0;
    KernelIsa isa = KernelIsa::scalar;  // kernel family the panels are laid out for
    bool f16 = false;                   // panels hold fp16 bit patterns (gemm_pack_b_f16)
    bool bf16 = false;                  // panels hold bf16 pairs (gemm_pack_b_bf16, gemm_bf16.h)
    Tensor panels;                      // per k-block: [N/NR][kc][NR], zero-padded (gemm.cpp)
};
PackedB gemm_pack_b(int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b,
                    KernelIsa isa = KernelIsa::best);
// Opt-in fp16 weight storage: the same panels rounded to IEEE fp16 (nearest even; values below
// the fp16 normal range, |b| < 6.1e-5, stored as zero, so every ISA's widening gives the same
// value), half the bytes. gemm_f32_packed widens them to fp32 on load and accumulates in fp32:
// the result equals gemm_f32_packed on the fp16-rounded weights (gemm_round_f16), bit for bit.
PackedB gemm_pack_b_f16(int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b,
                        KernelIsa isa = KernelIsa::best);
// The value gemm_pack_b_f16 stores for b, as a float.
float gemm_round_f16(float b);

// With a bf16 B (gemm_pack_b_bf16) this runs gemm_bf16_packed: A is rounded to bf16 too.
void gemm_f32_packed(int64_t M, const float* A, int64_t lda, const PackedB& B, const float* bias,
                     Act act, float* C, int64_t ldc);

// A row-major A is read in place by the micro-kernel, unless its rows are a multiple of 4 KiB
// apart: then a tile's rows would all map to one L1 set (measured 0.6x the speed) and each tile
// is copied to a scratch panel first. A leading dimension >= n that avoids that copy, for callers
// that choose their own buffer (e.g. feed_forward's hidden rows).
inline bool gemm_rows_alias(int64_t ld) { return ld % 1024 == 0; }
inline int64_t gemm_unaliased_ld(int64_t n) { return gemm_rows_alias(n) ? n + 16 : n; }

void gemm_f32(int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, bool trans_a,
              const float* B, int64_t ldb, bool trans_b, float beta, float* C, int64_t ldc,
              KernelIsa isa = KernelIsa::best);

// Naive twins (test oracles).
void gemm_f32_ref(int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, bool trans_a,
                  const float* B, int64_t ldb, bool trans_b, float beta, float* C, int64_t ldc);

// Per-thread scratch for kernels without an Arena argument: grows (heap) only when a larger size
// is first requested, then is reused, so steady-state frames make no allocation.
float* gemm_thread_scratch(int slot, int64_t floats);
// Touches every OpenMP worker's gemm_thread_scratch once per team (serial code only; a no-op
// after the first call): a gemm entry point calls it before its parallel region, so a worker
// that draws no job in the first frame does not allocate in a later one.
void gemm_warm_thread_scratch();

}  // namespace p3d
