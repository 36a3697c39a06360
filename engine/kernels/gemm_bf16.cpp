// bf16 GEMM (gemm_bf16.h): the AVX512-BF16 micro-kernel, its plain emulation (builds whose
// kernels are not AVX-512: same layout, same values, bf16_dot2 per lane), packing and the driver.
#include "engine/kernels/gemm_bf16.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "engine/check.h"
#include "engine/parallel.h"

#if defined(P3D_HAVE_VEC512)
#include <immintrin.h>
#define P3D_BF16_FAST 1
#define P3D_BF16_TARGET __attribute__((target("avx512f,avx512bw,avx512vl,avx512bf16")))
#endif

namespace p3d {

bool gemm_bf16_available() {
#if defined(P3D_BF16_FAST)
    return resolve_isa(KernelIsa::best) == KernelIsa::avx512 && __builtin_cpu_supports("avx512bf16");
#else
    return false;
#endif
}

static inline uint32_t f32_bits(float x) {
    uint32_t u;
    std::memcpy(&u, &x, 4);
    return u;
}
static inline float bits_f32(uint32_t u) {
    float f;
    std::memcpy(&f, &u, 4);
    return f;
}

uint16_t bf16_bits(float x) {
    const uint32_t u = f32_bits(x);
    if ((u & 0x7f800000u) == 0) return (uint16_t)((u >> 16) & 0x8000u);  // zero or denormal
    if ((u & 0x7f800000u) == 0x7f800000u) {
        if (u & 0x007fffffu) return (uint16_t)((u >> 16) | 0x0040u);  // NaN: quiet
        return (uint16_t)(u >> 16);                                       // infinity
    }
    return (uint16_t)((u + 0x7fffu + ((u >> 16) & 1u)) >> 16);  // nearest even (may carry to inf)
}

static inline float daz(float x) { return (f32_bits(x) & 0x7f800000u) == 0 ? std::copysign(0.f, x) : x; }

float bf16_dot2(float acc, uint16_t a0, uint16_t a1, uint16_t b0, uint16_t b1) {
    const float t = daz(std::fma(daz(bf16_to_f32(a1)), daz(bf16_to_f32(b1)), daz(acc)));
    return daz(std::fma(daz(bf16_to_f32(a0)), daz(bf16_to_f32(b0)), t));
}

int gemm_bf16_kblock(int64_t K) {
    // twice the fp32 block (gk::kblock's defaults): a bf16 pair panel of 2k rows is the bytes of an
    // fp32 panel of k, and the kernel's C reload is amortised over twice the pairs (bench_ukernel:
    // 86-89 % of the bf16 peak at kc 256, 89-93 % at 512). Blocks never change the sums: the fp32
    // accumulator goes to C and back exactly.
    const int kc = gk::kblock(K, 768, 512);
    return K <= kc ? kc : (kc + 1) / 2 * 2;
}

static inline uint32_t pair_of(float lo, float hi) { return (uint32_t)bf16_bits(lo) | ((uint32_t)bf16_bits(hi) << 16); }

namespace gkb {

#if defined(P3D_BF16_FAST)
// 32 floats (2 x 16, n valid) -> 32 bf16 in order, as VCVTNE2PS2BF16 rounds them.
P3D_BF16_TARGET static inline __m512i cvt32(const float* p, int n) {
    const __m512 lo = _mm512_maskz_loadu_ps((__mmask16)(n >= 16 ? 0xffff : (1u << n) - 1u), p);
    const int nh = std::max(0, n - 16);
    const __m512 hi = _mm512_maskz_loadu_ps((__mmask16)(nh >= 16 ? 0xffff : (1u << nh) - 1u), p + 16);
    return (__m512i)_mm512_cvtne2ps_pbh(hi, lo);
}

P3D_BF16_TARGET void convert_rows(const float* A, int64_t lda, int rows, int kc, uint32_t* dst, int64_t ldd) {
    for (int i = 0; i < rows; ++i) {
        const float* s = A + i * lda;
        uint32_t* d = dst + i * ldd;
        int k = 0;
        for (; k + 32 <= kc; k += 32) _mm512_storeu_si512(d + k / 2, cvt32(s + k, 32));
        if (k < kc) {
            const int np = (kc - k + 1) / 2;
            _mm512_mask_storeu_epi32(d + k / 2, (__mmask16)((1u << np) - 1u), cvt32(s + k, kc - k));
        }
    }
}

P3D_BF16_TARGET void pack_b_pairs(const float* X, int64_t ldx, int64_t n0, int nb, int kc, uint32_t* dst) {
    const int kp = (kc + 1) / 2, np = (nb + NR - 1) / NR;
    // word j of (row 2p cols c..c+15 | row 2p+1 cols c..c+15) -> pairs (col c+j/2): interleave
    alignas(64) static constexpr uint16_t kIdx[32] = {0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23,
                                                     8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31};
    const __m512i idx = _mm512_load_si512(kIdx);
    for (int p = 0; p < np; ++p) {
        uint32_t* d = dst + (int64_t)p * kp * NR;
        const int cols = std::min(NR, nb - p * NR);
        for (int q = 0; q < kp; ++q) {
            const float* r0 = X + (int64_t)(2 * q) * ldx + n0 + p * NR;
            const bool has1 = 2 * q + 1 < kc;
            for (int h = 0; h < 2; ++h) {
                const int n = std::clamp(cols - 16 * h, 0, 16);
                const __mmask16 m = (__mmask16)(n >= 16 ? 0xffff : (1u << n) - 1u);
                const __m512 x0 = _mm512_maskz_loadu_ps(m, r0 + 16 * h);
                const __m512 x1 = has1 ? _mm512_maskz_loadu_ps(m, r0 + ldx + 16 * h) : _mm512_setzero_ps();
                const __m512i w = (__m512i)_mm512_cvtne2ps_pbh(x1, x0);
                _mm512_storeu_si512(d + q * NR + 16 * h, _mm512_permutexvar_epi16(idx, w));
            }
        }
    }
}

// B16: the tile leaves as bf16 bits (c is a uint16_t*, ldc in elements; first = last = true), rounded
// by the VCVTNE2PS2BF16 that convert_rows uses, so it equals convert_rows of the fp32 tile.
template <int MRT, int NV, bool B16 = false>
P3D_BF16_TARGET static void uk(int kp, const uint32_t* __restrict a, int64_t lda, const uint32_t* __restrict b,
                               float* __restrict c, int64_t ldc, int nvalid, bool first, bool last, const gk::Epi& e,
                               int64_t m0, int64_t n0, gk::PfWalk* __restrict pw) {
    __m512 acc[MRT][NV];
    auto mask = [&](int v) {
        const int l = std::clamp(nvalid - v * 16, 0, 16);
        return (__mmask16)(l >= 16 ? 0xffff : (1u << l) - 1u);
    };
#pragma GCC unroll 16
    for (int i = 0; i < MRT; ++i)
#pragma GCC unroll 2
        for (int v = 0; v < NV; ++v)
            acc[i][v] = B16 || first ? _mm512_setzero_ps() : _mm512_maskz_loadu_ps(mask(v), c + i * ldc + v * 16);
    // the prefetch stream (as the fp32 kernel's): one line per k pair after the delay
    gk::PfCursor pf(pw, kp);
    for (int k = 0; k < kp; ++k) {
        pf.step(k);
        __m512bh bv[NV];
#pragma GCC unroll 2
        for (int v = 0; v < NV; ++v) bv[v] = (__m512bh)_mm512_loadu_si512(b + k * NR + v * 16);
#pragma GCC unroll 16
        for (int i = 0; i < MRT; ++i) {
            const __m512bh ai = (__m512bh)_mm512_set1_epi32((int)a[i * lda + k]);
#pragma GCC unroll 2
            for (int v = 0; v < NV; ++v) acc[i][v] = _mm512_dpbf16_ps(acc[i][v], ai, bv[v]);
        }
    }
    pf.done();
    // the fp32 kernel's epilogue order: bias_m, bias_n, residual, act
    auto epi = [&](int i, int v, __mmask16 m, __m512 x) {
        if (e.bias_m) x = _mm512_add_ps(x, _mm512_set1_ps(e.bias_m[m0 + i]));
        if (e.bias_n) x = _mm512_add_ps(x, _mm512_maskz_loadu_ps(m, e.bias_n + n0 + v * 16));
        if (e.res) x = _mm512_add_ps(x, _mm512_maskz_loadu_ps(m, e.res + (m0 + i) * e.ldr + n0 + v * 16));
        if (e.act == Act::relu) x = _mm512_max_ps(x, _mm512_setzero_ps());
        return x;
    };
    if constexpr (B16) {
        const __mmask32 m32 = nvalid >= 32 ? ~0u : (1u << nvalid) - 1u;
#pragma GCC unroll 16
        for (int i = 0; i < MRT; ++i) {
            uint16_t* cb = reinterpret_cast<uint16_t*>(c) + i * ldc;
            const __m512 x0 = epi(i, 0, mask(0), acc[i][0]);
            if constexpr (NV == 2)
                _mm512_mask_storeu_epi16(cb, m32, (__m512i)_mm512_cvtne2ps_pbh(epi(i, 1, mask(1), acc[i][1]), x0));
            else
                _mm256_mask_storeu_epi16(cb, (__mmask16)m32, (__m256i)_mm512_cvtneps_pbh(x0));
        }
    } else {
#pragma GCC unroll 16
        for (int i = 0; i < MRT; ++i)
#pragma GCC unroll 2
            for (int v = 0; v < NV; ++v) {
                const __mmask16 m = mask(v);
                if (!m) continue;
                __m512 x = acc[i][v];
                if (last) x = epi(i, v, m, x);
                _mm512_mask_storeu_ps(c + i * ldc + v * 16, m, x);
            }
    }
}

using UkFn = void (*)(int, const uint32_t*, int64_t, const uint32_t*, float*, int64_t, int, bool, bool, const gk::Epi&,
                      int64_t, int64_t, gk::PfWalk*);
template <int NV, bool B16, int... I>
static constexpr std::array<UkFn, sizeof...(I)> table(std::integer_sequence<int, I...>) {
    return {&uk<I + 1, NV, B16>...};
}

void ukernel(int mr, int kp, const uint32_t* a, int64_t lda, const uint32_t* b, float* c, int64_t ldc, int nvalid,
             bool first, bool last, const gk::Epi& e, int64_t m0, int64_t n0, gk::PfWalk* pw) {
    static constexpr auto t1 = table<1, false>(std::make_integer_sequence<int, MR>{});
    static constexpr auto t2 = table<2, false>(std::make_integer_sequence<int, MR>{});
    (nvalid <= 16 ? t1 : t2)[mr - 1](kp, a, lda, b, c, ldc, nvalid, first, last, e, m0, n0, pw);
}

void ukernel_b16(int mr, int kp, const uint32_t* a, int64_t lda, const uint32_t* b, uint16_t* c, int64_t ldc,
                 int nvalid, const gk::Epi& e, int64_t m0, int64_t n0) {
    static constexpr auto t1 = table<1, true>(std::make_integer_sequence<int, MR>{});
    static constexpr auto t2 = table<2, true>(std::make_integer_sequence<int, MR>{});
    (nvalid <= 16 ? t1 : t2)[mr - 1](kp, a, lda, b, reinterpret_cast<float*>(c), ldc, nvalid, true, true, e, m0, n0,
                                     nullptr);
}

#else  // plain emulation: the same layout and values, one lane at a time

void convert_rows(const float* A, int64_t lda, int rows, int kc, uint32_t* dst, int64_t ldd) {
    for (int i = 0; i < rows; ++i)
        for (int k = 0; k < kc; k += 2)
            dst[i * ldd + k / 2] = pair_of(A[i * lda + k], k + 1 < kc ? A[i * lda + k + 1] : 0.f);
}

void pack_b_pairs(const float* X, int64_t ldx, int64_t n0, int nb, int kc, uint32_t* dst) {
    const int kp = (kc + 1) / 2, np = (nb + NR - 1) / NR;
    for (int p = 0; p < np; ++p)
        for (int q = 0; q < kp; ++q)
            for (int j = 0; j < NR; ++j) {
                const int64_t n = n0 + p * NR + j;
                const bool in = p * NR + j < nb;
                const float lo = in ? X[2 * q * ldx + n] : 0.f;
                const float hi = in && 2 * q + 1 < kc ? X[(2 * q + 1) * ldx + n] : 0.f;
                dst[((int64_t)p * kp + q) * NR + j] = pair_of(lo, hi);
            }
}

void ukernel(int mr, int kp, const uint32_t* a, int64_t lda, const uint32_t* b, float* c, int64_t ldc, int nvalid,
             bool first, bool last, const gk::Epi& e, int64_t m0, int64_t n0, gk::PfWalk*) {
    for (int i = 0; i < mr; ++i)
        for (int j = 0; j < std::min(nvalid, NR); ++j) {
            float acc = first ? 0.f : c[i * ldc + j];
            for (int k = 0; k < kp; ++k) {
                const uint32_t x = a[i * lda + k], y = b[k * NR + j];
                acc = bf16_dot2(acc, (uint16_t)x, (uint16_t)(x >> 16), (uint16_t)y, (uint16_t)(y >> 16));
            }
            if (last) {
                if (e.bias_m) acc = acc + e.bias_m[m0 + i];
                if (e.bias_n) acc = acc + e.bias_n[n0 + j];
                if (e.res) acc = acc + e.res[(m0 + i) * e.ldr + n0 + j];
                if (e.act == Act::relu) acc = acc > 0.f ? acc : 0.f;
            }
            c[i * ldc + j] = acc;
        }
}

void ukernel_b16(int mr, int kp, const uint32_t* a, int64_t lda, const uint32_t* b, uint16_t* c, int64_t ldc,
                 int nvalid, const gk::Epi& e, int64_t m0, int64_t n0) {
    float t[MR * NR];
    ukernel(mr, kp, a, lda, b, t, NR, nvalid, true, true, e, m0, n0, nullptr);
    for (int i = 0; i < mr; ++i)
        for (int j = 0; j < std::min(nvalid, NR); ++j) c[i * ldc + j] = bf16_bits(t[i * NR + j]);
}
#endif

}  // namespace gkb

PackedB gemm_pack_b_bf16(int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b) {
    constexpr int NR = gkb::NR;
    PackedB p;
    p.K = K, p.N = N, p.bf16 = true;
    p.isa = resolve_isa(KernelIsa::best);
    const int64_t npad = (N + NR - 1) / NR * NR, kpairs = (K + 1) / 2;
    p.panels = Tensor::empty({std::max<int64_t>(kpairs * npad, 1)});
    uint32_t* dst = reinterpret_cast<uint32_t*>(p.panels.data());
    const int kcb = gemm_bf16_kblock(K);
    auto b_at = [&](int64_t k, int64_t n) { return trans_b ? B[n * ldb + k] : B[k * ldb + n]; };
    for (int64_t k0 = 0; k0 < K; k0 += kcb) {
        const int kc = (int)std::min<int64_t>(kcb, K - k0), kp = (kc + 1) / 2;
        uint32_t* blk = dst + k0 / 2 * npad;
        for (int64_t pn = 0; pn < npad / NR; ++pn)
            for (int q = 0; q < kp; ++q)
                for (int j = 0; j < NR; ++j) {
                    const int64_t n = pn * NR + j, k = k0 + 2 * q;
                    const float lo = n < N ? b_at(k, n) : 0.f;
                    const float hi = n < N && 2 * q + 1 < kc ? b_at(k + 1, n) : 0.f;
                    blk[(pn * kp + q) * NR + j] = pair_of(lo, hi);
                }
    }
    return p;
}

// The driver of gemm_bf16_packed (B16 = false: C is float*) and gemm_bf16_packed_b16 (C is
// uint16_t*, one K-block).
template <bool B16>
static void gemm_bf16_run(int64_t M, const float* A, int64_t lda, const PackedB& B, const float* bias, Act act,
                          void* Cv, int64_t ldc) {
    constexpr int MR = gkb::MR, NR = gkb::NR;
    const int64_t N = B.N, K = B.K;
    if (M <= 0 || N <= 0) return;
    P3D_CHECK(B.bf16, "gemm_bf16_packed: weights not packed as bf16");
    const int64_t npad = (N + NR - 1) / NR * NR;
    // job grid as gemm_f32_packed's (gemm.cpp job_grid): 8x8 tiles, shrunk until 4 jobs a thread
    int64_t mb = MR * 8, nb = NR * 8;
    const int64_t want = 4 * (int64_t)num_threads();
    auto jobs = [&] { return ((M + mb - 1) / mb) * ((N + nb - 1) / nb); };
    while (jobs() < want && (mb > MR || nb > NR)) {
        if (nb > NR && (nb >= mb || mb <= MR)) nb = std::max<int64_t>(NR, nb / 2 / NR * NR);
        else mb = std::max<int64_t>(MR, mb / 2 / MR * MR);
    }
    const int64_t jm = (M + mb - 1) / mb, jn = (N + nb - 1) / nb;
    const int kcb = gemm_bf16_kblock(K);
    const int64_t lds = (kcb + 1) / 2 + 16;  // A-pair scratch row stride (never a 4 KiB multiple)
    gk::Epi e;
    e.bias_n = bias;
    e.act = act;
    const uint32_t* panels = reinterpret_cast<const uint32_t*>(B.panels.data());
    parallel_for_dynamic(jm * jn, [&](int64_t j) {
        const int64_t m0 = (j / jn) * mb, n0 = (j % jn) * nb, m1 = std::min(M, m0 + mb), n1 = std::min(N, n0 + nb);
        uint32_t* as = reinterpret_cast<uint32_t*>(gemm_thread_scratch(0, MR * lds));
        for (int64_t k0 = 0; k0 < std::max<int64_t>(K, 1); k0 += kcb) {
            const int kc = (int)std::min<int64_t>(kcb, K - k0), kp = (kc + 1) / 2;
            const bool first = k0 == 0, last = k0 + kcb >= K;
            const uint32_t* blk = panels + k0 / 2 * npad;
            for (int64_t m = m0; m < m1; m += MR) {
                const int mr = (int)std::min<int64_t>(MR, m1 - m);
                gkb::convert_rows(A + m * lda + k0, lda, mr, kc, as, lds);
                for (int64_t n = n0; n < n1; n += NR) {
                    const int nv = (int)std::min<int64_t>(NR, n1 - n);
                    if constexpr (B16)
                        gkb::ukernel_b16(mr, kp, as, lds, blk + (n / NR) * kp * NR,
                                         static_cast<uint16_t*>(Cv) + m * ldc + n, ldc, nv, e, m, n);
                    else
                        gkb::ukernel(mr, kp, as, lds, blk + (n / NR) * kp * NR, static_cast<float*>(Cv) + m * ldc + n,
                                     ldc, nv, first, last, e, m, n);
                }
            }
        }
    });
}

void gemm_bf16_packed(int64_t M, const float* A, int64_t lda, const PackedB& B, const float* bias, Act act, float* C,
                      int64_t ldc) {
    gemm_bf16_run<false>(M, A, lda, B, bias, act, C, ldc);
}

bool gemm_bf16_b16_fits(const PackedB& B) { return B.bf16 && B.K <= gemm_bf16_kblock(B.K); }

void gemm_bf16_packed_b16(int64_t M, const float* A, int64_t lda, const PackedB& B, const float* bias, Act act,
                          uint16_t* C, int64_t ldc) {
    P3D_CHECK(gemm_bf16_b16_fits(B), "gemm_bf16_packed_b16: weights not bf16 in one K-block");
    gemm_warm_thread_scratch();  // as gemm_f32_packed does before it forwards to gemm_bf16_packed
    gemm_bf16_run<true>(M, A, lda, B, bias, act, C, ldc);
}

bool ffn_bf16_fits(const PackedB& up, const PackedB& down) {
    // up in one K-block (its epilogue then sees the final sums) and an even hidden width (the
    // hidden pairs are down's global k pairs)
    return up.bf16 && down.bf16 && down.K == up.N && up.K <= gemm_bf16_kblock(up.K) && up.N % 2 == 0;
}

static int64_t ffn_xa_ld(const PackedB& up) { return (up.K + 1) / 2 + 16; }  // never a 4 KiB multiple
static int64_t ffn_h_ld(const PackedB& up) { return up.N / 2 + 16; }

int64_t ffn_bf16_scratch(int64_t M, const PackedB& up) {
    const int64_t rows = (M + gkb::MR - 1) / gkb::MR * gkb::MR;
    return rows * (ffn_xa_ld(up) + ffn_h_ld(up));
}

void ffn_bf16_rows(int64_t M, const float* x, int64_t ldx, const PackedB& up, const float* bu, Act au,
                   const PackedB& down, const float* bd, Act ad, float* y, int64_t ldy, uint32_t* scratch) {
    constexpr int MR = gkb::MR, NR = gkb::NR, NB = 8;  // n-panels per block, as gemm_bf16_packed's jobs
    P3D_CHECK(ffn_bf16_fits(up, down), "ffn_bf16_rows: weights do not fit the fused bf16 FFN");
    if (M <= 0) return;
    const int64_t lxa = ffn_xa_ld(up), lh = ffn_h_ld(up), rows = (M + MR - 1) / MR * MR;
    uint32_t* xa = scratch;
    uint32_t* h = scratch + rows * lxa;
    const int kp1 = (int)((up.K + 1) / 2);
    for (int64_t m = 0; m < M; m += MR)
        gkb::convert_rows(x + m * ldx, ldx, (int)std::min<int64_t>(MR, M - m), (int)up.K, xa + m * lxa, lxa);
    // up: per block of NB n-panels, every m-panel; each tile leaves the kernel as bf16 pairs (ukernel_b16)
    const uint32_t* up_p = reinterpret_cast<const uint32_t*>(up.panels.data());
    gk::Epi eu;
    eu.bias_n = bu;
    eu.act = au;
    for (int64_t nb0 = 0; nb0 < up.N; nb0 += NB * NR)
        for (int64_t m = 0; m < M; m += MR) {
            const int mr = (int)std::min<int64_t>(MR, M - m);
            for (int64_t n = nb0; n < std::min<int64_t>(up.N, nb0 + NB * NR); n += NR) {
                const int nv = (int)std::min<int64_t>(NR, up.N - n);
                gkb::ukernel_b16(mr, kp1, xa + m * lxa, lxa, up_p + (n / NR) * kp1 * NR,
                                 reinterpret_cast<uint16_t*>(h + m * lh) + n, 2 * lh, nv, eu, m, n);
            }
        }
    // down: gemm_bf16_packed's K-blocks in order, A = the hidden pairs read in place
    const uint32_t* dn_p = reinterpret_cast<const uint32_t*>(down.panels.data());
    const int64_t npad = (down.N + NR - 1) / NR * NR;
    const int kcb = gemm_bf16_kblock(down.K);
    gk::Epi ed;
    ed.bias_n = bd;
    ed.act = ad;
    for (int64_t k0 = 0; k0 < down.K; k0 += kcb) {
        const int kc = (int)std::min<int64_t>(kcb, down.K - k0), kp = (kc + 1) / 2;
        const bool first = k0 == 0, last = k0 + kcb >= down.K;
        const uint32_t* blk = dn_p + k0 / 2 * npad;
        for (int64_t m = 0; m < M; m += MR) {
            const int mr = (int)std::min<int64_t>(MR, M - m);
            for (int64_t n = 0; n < down.N; n += NR)
                gkb::ukernel(mr, kp, h + m * lh + k0 / 2, lh, blk + (n / NR) * kp * NR, y + m * ldy + n, ldy,
                             (int)std::min<int64_t>(NR, down.N - n), first, last, ed, m, n);
        }
    }
}

void gemm_bf16_ref(int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, const float* B, int64_t ldb,
                   bool trans_b, const float* bias, Act act, float* C, int64_t ldc) {
    auto bh = [&](int64_t k, int64_t n) { return k < K ? bf16_bits(trans_b ? B[n * ldb + k] : B[k * ldb + n]) : 0; };
    auto ah = [&](int64_t m, int64_t k) { return k < K ? bf16_bits(A[m * lda + k]) : 0; };
    for (int64_t m = 0; m < M; ++m)
        for (int64_t n = 0; n < N; ++n) {
            float acc = 0.f;
            for (int64_t k = 0; k < K; k += 2)
                acc = bf16_dot2(acc, ah(m, k), ah(m, k + 1), bh(k, n), bh(k + 1, n));
            if (bias) acc = acc + bias[n];
            if (act == Act::relu) acc = acc > 0.f ? acc : 0.f;
            C[m * ldc + n] = acc;
        }
}

}  // namespace p3d
