// GEMM drivers over the shared micro-kernel (gemm_kernel.h): jobs are (row block x column block)
// macro tiles, distributed dynamically over threads; each job runs all of K in a fixed order.
#include "engine/kernels/gemm.h"

#include <cassert>

#include <cstring>

#include "engine/check.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/parallel.h"


namespace p3d {

KernelIsa resolve_isa(KernelIsa isa) {
    if (isa != KernelIsa::best) return isa;
#if defined(P3D_HAVE_VEC512)
    return KernelIsa::avx512;
#elif defined(P3D_HAVE_VEC256)
    return KernelIsa::avx2;
#elif defined(P3D_HAVE_VECNEON)
    return KernelIsa::neon;
#else
    return KernelIsa::scalar;
#endif
}

bool isa_available(KernelIsa isa) {
    switch (isa) {
        case KernelIsa::best:
        case KernelIsa::scalar: return true;
#ifdef P3D_HAVE_VEC512
        case KernelIsa::avx512: return true;
#endif
#ifdef P3D_HAVE_VEC256
        case KernelIsa::avx2: return true;
#endif
#ifdef P3D_HAVE_VECNEON
        case KernelIsa::neon: return true;
#endif
        default: return false;
    }
}

const char* isa_name(KernelIsa isa) {
    switch (resolve_isa(isa)) {
        case KernelIsa::avx512: return "avx512";
        case KernelIsa::avx2: return "avx2";
        case KernelIsa::neon: return "neon";
        default: return "scalar";
    }
}

// Per-thread packing buffers. Each is allocated once at its largest possible size (K blocks are
// <= 384 deep, job tiles <= 8 panels wide), so it never grows; and the first multi-threaded
// gemm call touches every thread's buffers, so that a thread which happens to draw no job in
// frame 1 (dynamic schedule) does not allocate in a later frame.
static constexpr int64_t kScratchCap[2] = {384 * 32, 384 * 8 * 64};

float* gemm_thread_scratch(int slot, int64_t floats) {
    struct Buf {
        float* p = nullptr;
        ~Buf() { aligned_free64(p); }
    };
    thread_local Buf bufs[2];
    assert(slot >= 0 && slot < 2 && floats <= kScratchCap[slot]);
    (void)floats;
    Buf& b = bufs[slot];
    if (!b.p) b.p = static_cast<float*>(aligned_alloc64((size_t)kScratchCap[slot] * sizeof(float)));
    return b.p;
}

// Serial part of a gemm call only (never inside a parallel region: run_serial() guards it).
// Per calling thread: every thread that runs a model (one per detector instance) has its own
// OpenMP team, whose workers are warmed on its first threaded call.
// Again after every set_num_threads on this thread: the runtime may have started new workers.
void gemm_warm_thread_scratch() {
    thread_local int warmed = 0, warmed_epoch = -1;
    if (run_serial() || (num_threads() <= warmed && thread_setting_epoch() == warmed_epoch)) return;
    warmed_epoch = thread_setting_epoch();
    const int t = num_threads();
    parallel_for(t, [](int64_t) {  // static schedule: one index per thread
        gemm_thread_scratch(0, 0);
        gemm_thread_scratch(1, 0);
    });
    warmed = t;
}

// Job grid: rows in blocks of mb (multiple of MR), columns in blocks of nb (multiple of NR),
// shrunk until every thread has a few jobs.
template <class V>
static void job_grid(int64_t M, int64_t N, int64_t& mb, int64_t& nb) {
    constexpr int MR = gk::Cfg<V>::MR, NR = gk::Cfg<V>::NV * V::W;
    mb = MR * 8;
    nb = NR * 8;
    const int64_t want = 4 * (int64_t)num_threads();
    auto jobs = [&] { return ((M + mb - 1) / mb) * ((N + nb - 1) / nb); };
    while (jobs() < want && (mb > MR || nb > NR)) {
        if (nb > NR && (nb >= mb || mb <= MR)) nb = std::max<int64_t>(NR, nb / 2 / NR * NR);
        else mb = std::max<int64_t>(MR, mb / 2 / MR * MR);
    }
}

template <class V>
static void pack_b_all(int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b, float* dst) {
    constexpr int NR = gk::Cfg<V>::NV * V::W;
    const int64_t npad = (N + NR - 1) / NR * NR;
    const int kcb = gk::kblock(K);
    for (int64_t k0 = 0; k0 < K; k0 += kcb) {
        const int kc = (int)std::min<int64_t>(kcb, K - k0);
        gk::pack_b_block<V>(B, ldb, trans_b, 0, (int)N, k0, kc, dst + k0 * npad);
    }
}

PackedB gemm_pack_b(int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b, KernelIsa isa) {
    PackedB p;
    p.K = K;
    p.N = N;
    p.isa = resolve_isa(isa);
    gk::dispatch(p.isa, [&]<class V>() {
        constexpr int NR = gk::Cfg<V>::NV * V::W;
        const int64_t npad = (N + NR - 1) / NR * NR;
        p.panels = Tensor::empty({std::max<int64_t>(K, 1), npad});
        pack_b_all<V>(K, N, B, ldb, trans_b, p.panels.data());
    });
    return p;
}

float gemm_round_f16(float b) {
    const uint16_t h = simd::float_to_half(b);
    return (h & 0x7c00u) == 0 ? (b < 0 ? -0.f : 0.f) : simd::half_to_float(h);  // subnormal -> 0
}

PackedB gemm_pack_b_f16(int64_t K, int64_t N, const float* B, int64_t ldb, bool trans_b, KernelIsa isa) {
    PackedB f = gemm_pack_b(K, N, B, ldb, trans_b, isa);
    PackedB p;
    p.K = K, p.N = N, p.isa = f.isa, p.f16 = true;
    const int64_t n = f.panels.numel();
    p.panels = Tensor::empty({(n + 1) / 2});
    const float* src = f.panels.data();
    uint16_t* dst = reinterpret_cast<uint16_t*>(p.panels.data());
    for (int64_t i = 0; i < n; ++i) {
        const uint16_t h = simd::float_to_half(src[i]);
        dst[i] = (h & 0x7c00u) == 0 ? (uint16_t)(h & 0x8000u) : h;
    }
    if (n % 2) dst[n] = 0;
    return p;
}

// One job over a row-major A (A points at element (0, 0)): the micro-kernel broadcasts straight
// from A's rows (no transposing pack: it cost ~20-30 % of DINO's linear layers, every A panel
// packed again for each column block), or, where the rows alias (gemm_rows_alias), from a copy of
// the tile's rows in thread scratch slot 0 with an unaliased stride (a plain copy, ~2 % of the
// tile's FMAs). Same k order either way.
template <class V, class GetB>
static void macro_tile_row_major_a(const float* A, int64_t lda, int64_t m0, int64_t m1, int64_t n0, int64_t n1,
                                   int64_t K, int kcb, GetB&& get_b, float* C, int64_t ldc, const gk::Epi& e,
                                   float* b_scratch) {
    constexpr int MR = gk::Cfg<V>::MR;
    if (!gemm_rows_alias(lda)) {
        auto get_a = [&](int64_t m, int, int64_t k0, int, float*) { return gk::AView{A + m * lda + k0, lda}; };
        gk::macro_tile<V>(m0, m1, n0, n1, K, kcb, get_a, get_b, C, ldc, e, nullptr, b_scratch);
        return;
    }
    float* as = gemm_thread_scratch(0, (int64_t)MR * (kcb + 32));
    auto get_a = [&](int64_t m, int mr, int64_t k0, int kc, float* s) {
        const int64_t st = (kc + 15) / 16 * 16 + 16;  // <= 400 floats: never aliases
        for (int i = 0; i < mr; ++i) std::memcpy(s + i * st, A + (m + i) * lda + k0, sizeof(float) * kc);
        return gk::AView{s, st};
    };
    gk::macro_tile<V>(m0, m1, n0, n1, K, kcb, get_a, get_b, C, ldc, e, as, b_scratch);
}

void gemm_f32_packed(int64_t M, const float* A, int64_t lda, const PackedB& B, const float* bias,
                     Act act, float* C, int64_t ldc) {
    const int64_t N = B.N, K = B.K;
    if (M <= 0 || N <= 0) return;
    if (B.bf16) {
        gemm_warm_thread_scratch();
        gemm_bf16_packed(M, A, lda, B, bias, act, C, ldc);
        return;
    }
    gk::dispatch(B.isa, [&]<class V>() {
        constexpr int NR = gk::Cfg<V>::NV * V::W;
        const int64_t npad = (N + NR - 1) / NR * NR;
        int64_t mb, nb;
        job_grid<V>(M, N, mb, nb);
        const int64_t jm = (M + mb - 1) / mb, jn = (N + nb - 1) / nb;
        const int kcb = gk::kblock(K);
        gk::Epi e;
        e.bias_n = bias;
        e.act = act;
        const float* panels = B.panels.data();
        const uint16_t* hpanels = reinterpret_cast<const uint16_t*>(panels);
        gemm_warm_thread_scratch();
        parallel_for_dynamic(jm * jn, [&](int64_t j) {
            const int64_t m0 = (j / jn) * mb, n0 = (j % jn) * nb, m1 = std::min(M, m0 + mb), n1 = std::min(N, n0 + nb);
            if (B.f16) {
                auto get_b = [&](int64_t n, int, int64_t k0, int kc, float*) {
                    return hpanels + k0 * npad + (n / NR) * kc * NR;
                };
                macro_tile_row_major_a<V>(A, lda, m0, m1, n0, n1, K, kcb, get_b, C, ldc, e, nullptr);
                return;
            }
            auto get_b = [&](int64_t n, int, int64_t k0, int kc, float*) {
                return panels + k0 * npad + (n / NR) * kc * NR;
            };
            macro_tile_row_major_a<V>(A, lda, m0, m1, n0, n1, K, kcb, get_b, C, ldc, e, nullptr);
        });
    });
}

void gemm_f32(int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, bool trans_a,
              const float* B, int64_t ldb, bool trans_b, float beta, float* C, int64_t ldc, KernelIsa isa) {
    if (M <= 0 || N <= 0) return;
    gk::dispatch(resolve_isa(isa), [&]<class V>() {
        constexpr int MR = gk::Cfg<V>::MR, NR = gk::Cfg<V>::NV * V::W;
        int64_t mb, nb;
        job_grid<V>(M, N, mb, nb);
        const int64_t jm = (M + mb - 1) / mb, jn = (N + nb - 1) / nb;
        const int kcb = gk::kblock(K);
        gk::Epi e;
        e.beta = beta;
        gemm_warm_thread_scratch();
        // Column-block-major job order: consecutive jobs share the packed-B block's source.
        parallel_for_dynamic(jm * jn, [&](int64_t j) {
            const int64_t m0 = (j % jm) * mb, n0 = (j / jm) * nb;
            float* bs = gemm_thread_scratch(1, (int64_t)kcb * ((nb + NR - 1) / NR * NR));
            auto get_b = [&](int64_t n, int nbb, int64_t k0, int kc, float* s) {
                gk::pack_b_block<V>(B, ldb, trans_b, n, nbb, k0, kc, s);
                return (const float*)s;
            };
            if (!trans_a) {
                macro_tile_row_major_a<V>(A, lda, m0, std::min(M, m0 + mb), n0, std::min(N, n0 + nb), K, kcb, get_b, C,
                                          ldc, e, bs);
                return;
            }
            float* as = gemm_thread_scratch(0, (int64_t)kcb * MR);
            auto get_a = [&](int64_t m, int mr, int64_t k0, int kc, float* s) {
                gk::pack_a_panel<V>(A, lda, trans_a, m, mr, k0, kc, s);
                return (const float*)s;
            };
            gk::macro_tile<V>(m0, std::min(M, m0 + mb), n0, std::min(N, n0 + nb), K, kcb, get_a, get_b, C, ldc, e, as,
                              bs);
        });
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
