#pragma once
// Internal: the register-tiled GEMM micro-kernel and the cache-blocked driver shared by gemm.cpp,
// conv2d.cpp and winograd.cpp. Written against engine/simd.h's Vec types, so the same template is
// instantiated for AVX-512 (14x32 tile), AVX2 (6x16), aarch64 NEON (8x12) and the scalar
// fallback (4x4).
//
// Packed operand layouts (all zero-padded, so the kernel runs a full NR-wide tile, or one vector
// wide for a tail tile whose columns fit in one vector):
//   A micro-panel: [kc][MR]   (MR rows of A interleaved per k)  -- broadcast operand
//   B micro-panel: [kc][NR]   (NR columns of B per k)           -- vector operand
// C[m, n] for one tile is produced by one call sequence over k-blocks in increasing k order, so
// the result never depends on how tiles are distributed over threads.
#include <algorithm>
#include <array>
#include <cstdint>
#include <type_traits>
#include <utility>

#include "engine/check.h"
#include "engine/kernels/act.h"
#include "engine/cache_info.h"
#include "engine/simd.h"

namespace p3d {

// Which micro-kernel family to run. `best` = the widest one this build has.
enum class KernelIsa { best, avx512, avx2, scalar, neon };

namespace gk {

template <class V>
struct Cfg;
template <>
struct Cfg<simd::VecScalar> {
    static constexpr int MR = 4, NV = 4;
};
#ifdef P3D_HAVE_VEC256
template <>
struct Cfg<simd::Vec256> {
    static constexpr int MR = 6, NV = 2;
};
#endif
#ifdef P3D_HAVE_VEC512
template <>
struct Cfg<simd::Vec512> {
    static constexpr int MR = 14, NV = 2;
};
#endif
#ifdef P3D_HAVE_VECNEON
// 32 128-bit registers, two FMA pipes (Cortex-A76 / A78AE / A55-class): 8 rows x 3 vectors = 24
// accumulators + 3 B vectors + A broadcasts fit in the register file; per k step 3 B loads and
// 8 broadcasts feed 24 FMAs (12x8 would need 12 broadcasts for the same 24).
template <>
struct Cfg<simd::VecNeon> {
    static constexpr int MR = 8, NV = 3;
};
#endif

// Epilogue of the last k-block: v = act(acc + bias_m[row] + bias_n[col] + res[row, col]).
// beta: the first k-block starts from beta * C instead of 0 (gemm_f32's C += semantics).
struct Epi {
    const float* bias_m = nullptr;  // [M] per row, or null
    const float* bias_n = nullptr;  // [N] per column, or null
    const float* res = nullptr;     // [M, ldr] residual aligned with C, or null
    int64_t ldr = 0;
    float beta = 0.f;
    Act act = Act::none;
};

// How the micro-kernel finds row k of its B panel: packed (b + k*NR), strided (B read in place,
// b + k*ldb) or offsets (B read in place through a row table, b + boff[k]; the phased conv).
enum class BMode { packed, strided, offsets };

// A software-prefetch stream (into L2) that the kernel spreads over its k loop, one cache line
// per k step: the lines of the block the thread reads next. Line run (r, j) starts at
// base + off[r] (or base + r * ld without a table) + j * ld2 and is `cols` floats long; r < rows,
// j < nsub. The first `delay` k steps issue nothing, so the lines arrive shortly before use and
// are not evicted by the block in flight (macro_tile sets it). Issued in bursts between kernel
// calls instead, the prefetches fill the miss queue and stall the FMA loop (measured 2x slower on
// a 256-row 1x1 conv whose B streams from DRAM).
// A second run, `then`, is walked after the first (rows of cols floats, ld apart): the next
// block's weights, which do not stay in L2 between blocks on the large layers.
struct PfWalk {
    const float* base = nullptr;
    const int64_t* off = nullptr;
    int64_t ld = 0, ld2 = 0, delay = 0;
    int rows = 0, nsub = 1, cols = 0, r = 0, j = 0, c = 0;
    const float* tbase = nullptr;
    int64_t tld = 0;
    int trows = 0, tcols = 0;
    void set(const float* b, const int64_t* o, int64_t l, int nrows, int ncols, int nsub_ = 1, int64_t l2 = 0) {
        base = b, off = o, ld = l, ld2 = l2, rows = ncols > 0 && nsub_ > 0 ? nrows : 0, nsub = std::max(nsub_, 1);
        cols = ncols, r = j = c = 0, delay = 0, trows = 0;
    }
    void then(const float* b, int64_t l, int nrows, int ncols) { tbase = b, tld = l, trows = ncols > 0 ? nrows : 0, tcols = ncols; }
    int64_t lines() const { return (int64_t)rows * nsub * ((cols + 15) / 16) + (int64_t)trows * ((tcols + 15) / 16); }
    void advance() {  // the first run is done: walk the second (the delay left carries over)
        base = tbase, off = nullptr, ld = tld, ld2 = 0, rows = trows, nsub = 1, cols = tcols;
        r = j = c = 0, trows = 0;
    }
};

// One kernel call's view of a PfWalk (or of none), its position in locals: step(k) prefetches the
// next line (to L2) once k is past the walk's remaining delay, done() stores the position back.
struct PfCursor {
    PfWalk* pw;
    const float* base;
    const int64_t* off;
    int64_t ld, ld2;
    int r, j, c, rows, nsub, cols, kskip;
    // always inline: an out-of-line call between the accumulators' setup and the k loop makes
    // the kernel save all of them to the stack (GCC 12 stopped inlining it once the bf16 kernel
    // had more instantiations: the bf16 frame ~2 % slower)
    [[gnu::always_inline]] PfCursor(PfWalk* p, int ksteps)
        : pw(p), base(p ? p->base : nullptr), off(p ? p->off : nullptr), ld(p ? p->ld : 0), ld2(p ? p->ld2 : 0),
          r(p ? p->r : 0), j(p ? p->j : 0), c(p ? p->c : 0), rows(p ? p->rows : 0), nsub(p ? p->nsub : 1),
          cols(p ? p->cols : 0), kskip(p ? (int)std::min<int64_t>(ksteps, p->delay) : 0) {
        if (p) p->delay -= kskip;
    }
    [[gnu::always_inline]] void step(int k) {
        if (k >= kskip && r < rows) {
            __builtin_prefetch(base + (off ? off[r] : r * ld) + j * ld2 + c, 0, 2);
            if ((c += 16) >= cols) {
                c = 0;
                if (++j == nsub) j = 0, ++r;
            }
        }
    }
    [[gnu::always_inline]] void done() {
        if (!pw) return;
        pw->r = r, pw->j = j, pw->c = c;
        if (r >= rows && pw->trows > 0) pw->advance();
    }
};

// Whether the kernel reads a packed A panel as vectors and multiplies by lane (V::fma_lane, 4 lanes,
// MR a multiple of 4: VecNeon) instead of broadcasting each element.
template <class V, bool AStrided>
constexpr bool kLaneA = !AStrided && V::W == 4 && Cfg<V>::MR % 4 == 0 && requires(V x) { V::template fma_lane<0>(x, x, x); };

// acc[MRT x NR] (+)= A[kc x MRT] * B[kc x NR]; a is a packed panel (element (k, i) at a[k*MR + i])
// or, AStrided, A read in place (row i at a + i*lda: the kernel broadcasts straight from the rows,
// each cache line serving 16 k steps, so no packing pass); B rows as `Mode` says (in place: NR
// readable floats per row).
// nvalid: columns of the tile that exist in C (the rest is padding, never stored).
// pw: the prefetch stream to advance, or null.
// NVT: vectors of the tile's NR columns computed (< NV: a narrow tail tile, nvalid <= NVT * W; the
// B rows are still NR apart in a packed panel, only their first NVT * W floats are read).
// HalfB: the packed B panel holds fp16 bit patterns (uint16_t, same [kc][NR] layout; b is their
// address), widened to fp32 on load (V::load_h, exact); the arithmetic stays fp32.
template <class V, int MRT, BMode Mode = BMode::packed, bool AStrided = false, int NVT = Cfg<V>::NV,
          bool HalfB = false>
void ukernel(int kc, const float* __restrict a, int64_t lda, const float* __restrict b, int64_t ldb,
             const int64_t* __restrict boff, float* __restrict c, int64_t ldc, int nvalid, bool first, bool last,
             const Epi& e, int64_t m0, int64_t n0, PfWalk* __restrict pw) {
    constexpr int MR = Cfg<V>::MR, NV = NVT, W = V::W, NR = Cfg<V>::NV * W;
    static_assert(NVT >= 1 && NVT <= Cfg<V>::NV);
    static_assert(!HalfB || Mode == BMode::packed);
    const int64_t bs = Mode == BMode::strided ? ldb : NR;
    V acc[MRT][NV];
    auto lanes = [&](int v) { return std::clamp(nvalid - v * W, 0, W); };
    if (first && e.beta == 0.f) {
#pragma GCC unroll 16
        for (int i = 0; i < MRT; ++i)
#pragma GCC unroll 4
            for (int v = 0; v < NV; ++v) acc[i][v] = V::zero();
    } else {
        const V bt = V::set1(first ? e.beta : 1.f);
#pragma GCC unroll 16
        for (int i = 0; i < MRT; ++i)
#pragma GCC unroll 16
            for (int v = 0; v < NV; ++v) {
                int l = lanes(v);
                V x = l == W ? V::load(c + i * ldc + v * W) : V::load_n(c + i * ldc + v * W, l);
                acc[i][v] = first ? x * bt : x;
            }
    }
    PfCursor pf(pw, kc);
    for (int k = 0; k < kc; ++k) {
        pf.step(k);
        V bv[NV];
        if constexpr (HalfB) {
            const uint16_t* bk = reinterpret_cast<const uint16_t*>(b) + k * NR;
#pragma GCC unroll 4
            for (int v = 0; v < NV; ++v) bv[v] = V::load_h(bk + v * W);
        } else {
            const float* bk = Mode == BMode::offsets ? b + boff[k] : b + k * bs;
#pragma GCC unroll 4
            for (int v = 0; v < NV; ++v) bv[v] = V::load(bk + v * W);
        }
        if constexpr (kLaneA<V, AStrided>) {
            // the panel's k-th MR values as MR/4 vectors, each FMA taking its row's lane: 2 A
            // registers instead of 8 broadcasts, so 24 accumulators + 3 B fit in 32 (NEON).
            // Rows as a template pack, so every lane index is a constant.
            V aq[(MRT + 3) / 4];
#pragma GCC unroll 4
            for (int q = 0; q < (MRT + 3) / 4; ++q) aq[q] = V::load(a + k * MR + 4 * q);  // rows padded to MR
            [&]<int... I>(std::integer_sequence<int, I...>) {
                (
                    [&] {
#pragma GCC unroll 4
                        for (int v = 0; v < NV; ++v) acc[I][v] = V::template fma_lane<I % 4>(aq[I / 4], bv[v], acc[I][v]);
                    }(),
                    ...);
            }(std::make_integer_sequence<int, MRT>{});
        } else {
#pragma GCC unroll 16
            for (int i = 0; i < MRT; ++i) {
                const V ai = V::set1(AStrided ? a[i * lda + k] : a[k * MR + i]);
#pragma GCC unroll 4
                for (int v = 0; v < NV; ++v) acc[i][v] = fma(ai, bv[v], acc[i][v]);
            }
        }
    }
    pf.done();
    if (last) {
#pragma GCC unroll 16
        for (int i = 0; i < MRT; ++i) {
            const V bm = V::set1(e.bias_m ? e.bias_m[m0 + i] : 0.f);
#pragma GCC unroll 16
            for (int v = 0; v < NV; ++v) {
                int l = lanes(v);
                if (l == 0) continue;
                V x = acc[i][v];
                if (e.bias_m) x = x + bm;
                if (e.bias_n) x = x + (l == W ? V::load(e.bias_n + n0 + v * W) : V::load_n(e.bias_n + n0 + v * W, l));
                if (e.res) {
                    const float* r = e.res + (m0 + i) * e.ldr + n0 + v * W;
                    x = x + (l == W ? V::load(r) : V::load_n(r, l));
                }
                if (e.act == Act::relu) x = max(x, V::zero());
                acc[i][v] = x;
            }
        }
    }
#pragma GCC unroll 16
    for (int i = 0; i < MRT; ++i)
#pragma GCC unroll 16
        for (int v = 0; v < NV; ++v) {
            int l = lanes(v);
            if (l == W)
                acc[i][v].store(c + i * ldc + v * W);
            else if (l > 0)
                acc[i][v].store_n(c + i * ldc + v * W, l);
        }
}

template <class V>
using UkFn = void (*)(int, const float*, int64_t, const float*, int64_t, const int64_t*, float*, int64_t, int, bool, bool,
                      const Epi&, int64_t, int64_t, PfWalk*);

template <class V, BMode Mode, bool AStrided, int NVT, bool HalfB, int... I>
constexpr auto make_table(std::integer_sequence<int, I...>) {
    return std::array<UkFn<V>, sizeof...(I)>{&ukernel<V, I + 1, Mode, AStrided, NVT, HalfB>...};
}
// table[mr - 1] runs an mr-row tile (NVT vectors wide).
template <class V, BMode Mode = BMode::packed, bool AStrided = false, int NVT = Cfg<V>::NV, bool HalfB = false>
inline const auto& ukernels() {
    static constexpr auto t = make_table<V, Mode, AStrided, NVT, HalfB>(std::make_integer_sequence<int, Cfg<V>::MR>{});
    return t;
}
// The kernel for an mr-row tile with nvalid existing columns: full width, or one vector wide
// when the columns fit in one (a tail tile costs about half: measured on Winograd's GEMMs).
template <class V, BMode Mode, bool AStrided, bool HalfB = false>
inline UkFn<V> ukernel_for(int mr, int nvalid) {
    if constexpr (Cfg<V>::NV > 1)
        if (nvalid <= V::W) return ukernels<V, Mode, AStrided, 1, HalfB>()[mr - 1];
    return ukernels<V, Mode, AStrided, Cfg<V>::NV, HalfB>()[mr - 1];
}

// What get_a may return instead of a packed panel: A read in place, row i of the tile at
// p + i * lda (p already points at the tile's first row and the K-block's first column).
struct AView {
    const float* p;
    int64_t lda;
};

// What get_b may return instead of packed panels: B read in place, panel p at p + p * NR,
// row k at + k * ldb (every panel must have NR readable floats per row).
struct BView {
    const float* p;
    int64_t ldb;
};
// Or B read in place through a row table: panel p at p + p * NR, row k at + off[k] (off already
// points at the K-block's first row).
struct BOffs {
    const float* p;
    const int64_t* off;
};

// Packs rows [m0, m0+mr) x k [k0, k0+kc) of a row-major (or transposed) A into an [kc][MR] panel.
template <class V>
void pack_a_panel(const float* A, int64_t lda, bool trans, int64_t m0, int mr, int64_t k0, int kc, float* dst) {
    constexpr int MR = Cfg<V>::MR;
    for (int k = 0; k < kc; ++k) {
        float* d = dst + k * MR;
        if (trans) {
            const float* s = A + (k0 + k) * lda + m0;
            for (int i = 0; i < mr; ++i) d[i] = s[i];
        } else {
            for (int i = 0; i < mr; ++i) d[i] = A[(m0 + i) * lda + k0 + k];
        }
        for (int i = mr; i < MR; ++i) d[i] = 0.f;
    }
}

// Packs columns [n0, n0+nb) x k [k0, k0+kc) of a row-major (or transposed) B into nb/NR panels
// [kc][NR] (zero-padded to a multiple of NR).
template <class V>
void pack_b_block(const float* B, int64_t ldb, bool trans, int64_t n0, int nb, int64_t k0, int kc, float* dst) {
    constexpr int NR = Cfg<V>::NV * V::W;
    const int np = (nb + NR - 1) / NR;
    for (int p = 0; p < np; ++p) {
        const int cols = std::min(NR, nb - p * NR);
        float* d = dst + (int64_t)p * kc * NR;
        if (trans) {
            for (int j = 0; j < cols; ++j) {
                const float* s = B + (n0 + p * NR + j) * ldb + k0;
                for (int k = 0; k < kc; ++k) d[k * NR + j] = s[k];
            }
            for (int k = 0; k < kc; ++k)
                for (int j = cols; j < NR; ++j) d[k * NR + j] = 0.f;
        } else {
            for (int k = 0; k < kc; ++k) {
                const float* s = B + (k0 + k) * ldb + n0 + p * NR;
                for (int j = 0; j < cols; ++j) d[k * NR + j] = s[j];
                for (int j = cols; j < NR; ++j) d[k * NR + j] = 0.f;
            }
        }
    }
}

// K-block length: one block up to `one`, else equal blocks of ~`blk` (balanced, deterministic).
// The default suits packed B (a packed K-block x column block must stay in L2); B read in place
// has no block to keep, and longer blocks halve the kernel's C reloads (2-6 % on ResNet's
// 1x1 and phased 3x3 convs, measured).
inline int kblock(int64_t K, int64_t one = 384, int64_t blk = 256) {
    if (K <= one) return (int)std::max<int64_t>(K, 1);
    int64_t nb = (K + blk - 1) / blk;
    return (int)((K + nb - 1) / nb);
}
inline int kblock_in_place(int64_t K) { return kblock(K, 640, 512); }

// macro_tile's B-outer order pays for long K-blocks (the kernel, not C traffic, dominates) whose
// weight block for the job's rows stays in L2: at most 3/4 of this CPU's L2 (measured on
// ResNet-101's convs with a 1 MB L2: 3-6 % on the layer1-3 reduce 1x1s and phased 3x3s; worse
// for short K-blocks and L2-sized weight blocks). Tile order only: the sums are the same.
inline bool b_outer_pays(int kc, int64_t rows) { return kc >= 256 && rows * kc * 4 <= cache_info().l2 / 4 * 3; }

// One job's macro tile: C[m0:m1, n0:n1] over all K, in K-blocks of kcb (the last may be short).
//   get_a(m0, mr, k0, kc, scratch) -> [kc][MR] panel, or an AView of A in place;  get_b(n0, nb, k0, kc, scratch) -> packed
//   panels (const float*, or const uint16_t*: fp16 panels, see ukernel's HalfB), a BView or a BOffs of B in place;
//   pw: a prefetch stream the kernel calls advance (get_b may set it for the block after this one).
//   cm: where virtual column n (a panel's first) lives: column cm.c(n) of C (and of the
//   residual), cm.b(n) - cm.b(n0) floats past an in-place B's panel 0; cm.valid(n, n1, NR) of its
//   NR columns exist. IdCols: virtual = real columns, panels NR apart.
// C points at element (0, 0); rows stride ldc.
struct IdCols {
    int64_t c(int64_t n) const { return n; }
    int64_t b(int64_t n) const { return n; }
    int valid(int64_t n, int64_t n1, int nr) const { return (int)std::min<int64_t>(nr, n1 - n); }
};
template <class V, bool BOuter = false, class GetA, class GetB, class ColMap = IdCols>
void macro_tile(int64_t m0, int64_t m1, int64_t n0, int64_t n1, int64_t K, int kcb, GetA&& get_a, GetB&& get_b, float* C,
                int64_t ldc, const Epi& e, float* a_scratch, float* b_scratch, PfWalk* pw = nullptr,
                const ColMap& cm = ColMap()) {
    constexpr int MR = Cfg<V>::MR, NR = Cfg<V>::NV * V::W;
    const int nb = (int)(n1 - n0);
    for (int64_t k0 = 0; k0 < std::max<int64_t>(K, 1); k0 += kcb) {
        const int kc = (int)std::min<int64_t>(kcb, K - k0);
        const bool first = k0 == 0, last = k0 + kcb >= K;
        const auto bret = get_b(n0, nb, k0, kc, b_scratch);
        using BR = std::decay_t<decltype(bret)>;
        constexpr BMode mode = std::is_same_v<BR, BView>   ? BMode::strided
                               : std::is_same_v<BR, BOffs> ? BMode::offsets
                                                           : BMode::packed;
        constexpr bool half = std::is_same_v<BR, const uint16_t*>;
        using AR = std::decay_t<decltype(get_a(m0, 1, k0, kc, a_scratch))>;
        constexpr bool astr = std::is_same_v<AR, AView>;
        const float* bp;
        const int64_t* boff = nullptr;
        int64_t ldb, pstride = 0;  // pstride: packed panels only (in place: the column map)
        if constexpr (mode == BMode::strided)
            bp = bret.p, ldb = bret.ldb;
        else if constexpr (mode == BMode::offsets)
            bp = bret.p, boff = bret.off, ldb = 0;
        else if constexpr (half)  // the kernel gets the fp16 panels' address as a float pointer
            bp = reinterpret_cast<const float*>(bret), ldb = NR, pstride = (int64_t)kc * NR;
        else
            bp = bret, ldb = NR, pstride = (int64_t)kc * NR;
        const int nmp = (int)((m1 - m0 + MR - 1) / MR), npp = (nb + NR - 1) / NR, nsteps = nmp * npp;
        // the prefetch stream get_b set up ends by 3/4 of this block's k steps
        if (pw) pw->delay = std::max<int64_t>(0, (int64_t)nsteps * kc * 3 / 4 - pw->lines());
        // Tile order: m-panel outer (the A panel stays in L1 across the row of B panels) or, with
        // BOuter, B panel outer (the B panel is reused by every m-panel while hot; A, the whole
        // K-block of weights for m0..m1, stays in L2): needs get_a to be a pure lookup.
        auto tile_mp = [&](int t, int64_t& m, int& p) {
            if (BOuter)
                m = m0 + (int64_t)(t % nmp) * MR, p = t / nmp;
            else
                m = m0 + (int64_t)(t / npp) * MR, p = t % npp;
        };
        const float* ap = nullptr;
        int64_t am = -1, alda = 0;
        for (int t = 0; t < nsteps; ++t) {
            int64_t m;
            int p;
            tile_mp(t, m, p);
            const int mr = (int)std::min<int64_t>(MR, m1 - m);
            if (m != am) {
                const auto ar = get_a(m, mr, k0, kc, a_scratch);
                if constexpr (astr)
                    ap = ar.p, alda = ar.lda;
                else
                    ap = ar;
                am = m;
            }
            const int64_t n = n0 + p * NR;
            if (t + 1 < nsteps) {  // the next tile's C rows (and residual rows on the last K-block)
                                   // are requested now, so its epilogue and stores do not wait on
                                   // memory: rows are ldc apart, every one its own stream
                int64_t mn;
                int pn;
                tile_mp(t + 1, mn, pn);
                const int64_t nn = cm.c(n0 + pn * NR);
                const int rows = (int)std::min<int64_t>(MR, m1 - mn);
                for (int i = 0; i < rows; ++i) {
                    float* cr = C + (mn + i) * ldc + nn;
                    __builtin_prefetch(cr, 1, 3);
                    __builtin_prefetch(cr + NR - 1, 1, 3);
                    if (last && e.res) {
                        const float* rr = e.res + (mn + i) * e.ldr + nn;
                        __builtin_prefetch(rr, 0, 3);
                        __builtin_prefetch(rr + NR - 1, 0, 3);
                    }
                }
            }
            const float* bpp = half ? reinterpret_cast<const float*>(reinterpret_cast<const uint16_t*>(bp) + p * pstride)
                               : mode == BMode::packed ? bp + p * pstride
                                                       : bp + (cm.b(n) - cm.b(n0));
            const int64_t cn = cm.c(n);
            const int nv = cm.valid(n, n1, NR);
            ukernel_for<V, mode, astr, half>(mr, nv)(kc, ap, alda, bpp, ldb, boff, C + m * ldc + cn, ldc, nv, first, last, e, m, cn, pw);
        }
    }
}

// macro_tile in the tile order chosen at run time (b_outer: see b_outer_pays).
template <class V, class... Args>
void macro_tile_ordered(bool b_outer, Args&&... args) {
    if (b_outer)
        macro_tile<V, true>(std::forward<Args>(args)...);
    else
        macro_tile<V, false>(std::forward<Args>(args)...);
}

// Calls fn.template operator()<V>() for the Vec type of `isa`.
// isa must be resolved (not best).
template <class F>
void dispatch(KernelIsa isa, F&& fn) {
    switch (isa) {
#ifdef P3D_HAVE_VEC512
        case KernelIsa::avx512: fn.template operator()<simd::Vec512>(); return;
#endif
#ifdef P3D_HAVE_VEC256
        case KernelIsa::avx2: fn.template operator()<simd::Vec256>(); return;
#endif
#ifdef P3D_HAVE_VECNEON
        case KernelIsa::neon: fn.template operator()<simd::VecNeon>(); return;
#endif
        case KernelIsa::scalar: fn.template operator()<simd::VecScalar>(); return;
        default: P3D_CHECK(false, "kernel ISA ", (int)isa, " not compiled into this build");
    }
}

}  // namespace gk
}  // namespace p3d
