// Small-cout direct convolution (see conv2d_small.h). One job = one output row of one image; the
// row is cut into column blocks of NV vectors, and each block runs the whole K loop with its
// CO x NV accumulators in registers: per tap, CO weight broadcasts, NV input loads, CO*NV FMAs.
// Weights come from conv2d_pack's panels: w(co, k) = packed[((co/MR)*K + k)*MR + co%MR].
#include "engine/kernels/conv2d_small.h"

#include <algorithm>
#include <array>
#include <cassert>
#include <type_traits>
#include <utility>

#include "engine/parallel.h"


namespace p3d {

namespace {

// Vector registers of the ISA (sizes the CO x NV accumulator block).
template <class V>
constexpr int kRegs = 16;
#ifdef P3D_HAVE_VEC512
template <>
constexpr int kRegs<simd::Vec512> = 32;
#endif
#ifdef P3D_HAVE_VECNEON
template <>
constexpr int kRegs<simd::VecNeon> = 32;
#endif

// Most column vectors per block: CO*NV accumulators + CO broadcast weights + 1 input must fit in
// the registers. The FMA needs ~16 independent chains to reach peak (measured: 8 chains give 60 %),
// so more vectors are better up to there; 16 x 16 lanes also covers a 256-wide row in one block.
template <class V, int CO>
constexpr int kNvMax = std::clamp((kRegs<V> - CO - 1) / CO, 1, V::W == 1 ? 8 : 16);

// Partial loads: lanes t in [lo, hi) = p[t], the other lanes 0, never touching the others (masked
// loads suppress faults, so p may point before the row start: only the selected lanes are read).
template <class V>
struct Lanes;
template <>
struct Lanes<simd::VecScalar> {
    using Mask = bool;
    static Mask make(int lo, int hi) { return lo < hi; }
    static simd::VecScalar load(const float* p, Mask m) { return {m ? *p : 0.f}; }
};
#ifdef P3D_HAVE_VEC256
template <>
struct Lanes<simd::Vec256> {
    using Mask = __m256i;
    static Mask make(int lo, int hi) {
        const __m256i t = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        return _mm256_and_si256(_mm256_cmpgt_epi32(t, _mm256_set1_epi32(lo - 1)),
                                _mm256_cmpgt_epi32(_mm256_set1_epi32(hi), t));
    }
    static simd::Vec256 load(const float* p, Mask m) { return {_mm256_maskload_ps(p, m)}; }
};
#endif
#ifdef P3D_HAVE_VEC512
template <>
struct Lanes<simd::Vec512> {
    using Mask = __mmask16;
    static Mask make(int lo, int hi) { return lo < hi ? (Mask)(((1u << hi) - 1u) & ~((1u << lo) - 1u)) : 0; }
    static simd::Vec512 load(const float* p, Mask m) { return {_mm512_maskz_loadu_ps(m, p)}; }
};
#endif

#ifdef P3D_HAVE_VECNEON
template <>
struct Lanes<simd::VecNeon> {  // no masked loads: the selected lanes one by one
    struct Mask {
        int lo, hi;
    };
    static Mask make(int lo, int hi) { return {lo, hi}; }
    static simd::VecNeon load(const float* p, Mask m) {
        float b[4] = {0.f, 0.f, 0.f, 0.f};
        for (int t = m.lo; t < m.hi; ++t) b[t] = p[t];
        return simd::VecNeon::load(b);
    }
};
#endif

// Mask of the lanes of the vector starting at input column sv that lie inside a row of Win.
template <class V>
inline typename Lanes<V>::Mask row_mask(int sv, int Win) {
    return Lanes<V>::make(std::clamp(-sv, 0, V::W), std::clamp(Win - sv, 0, V::W));
}

// Taps kj up to this get their edge masks from a table (larger kw: computed per tap).
constexpr int kMaxKwTable = 16;

struct Job {
    const Conv2dShape* s;
    const float* x;         // image n: [cin, h, w]
    const float* w;         // packed panels
    int64_t K;              // cin*kh*kw
    const float* bias;      // [cout] or null
    const float* residual;  // image n: [cout, oh, ow] or null
    Act act;
    float* y;  // image n: [cout, oh, ow]
};

// Keeps a loaded vector in a register: otherwise GCC folds the load into each of the CO FMAs
// (CO loads of the same vector per tap instead of one).
template <class V>
inline void in_reg(V& x) {
#if defined(__aarch64__)
    if constexpr (V::W > 1) asm("" : "+w"(x.v));  // "w": a NEON register
#else
    if constexpr (V::W > 1) asm("" : "+v"(x.v));
#endif
}

// One column block [c0, c0 + NV*W) of output row oh, all CO channels:
// acc[co][v] = sum_k w(co, k) * x_k(v) (fma, k increasing; taps on rows outside the image
// skipped, columns outside read as 0), then y = act(acc + bias + residual).
template <class V, int CO, int NV>
void conv_block(const Job& j, int oh, int c0) {
    using L = Lanes<V>;
    constexpr int W = V::W, MR = gk::Cfg<V>::MR;
    const Conv2dShape& s = *j.s;
    const Conv2dGeom& g = s.g;
    const int H = s.h, Win = s.w, OW = s.ow();
    const int cin = g.cin, kh = g.kh, kw = g.kw, ph = g.ph, dh = g.dh, dw = g.dw, sbase = c0 - g.pw;
    const int64_t HW = (int64_t)H * Win;
    const float* wb[CO];
    for (int co = 0; co < CO; ++co) wb[co] = j.w + ((int64_t)(co / MR) * j.K) * MR + co % MR;
    // Mode 0: every tap reads all NV vectors inside the row (plain loads). Mode 1: only the first
    // and last vectors can cross the row ends (the usual case: pad, dilation < W); their masks per
    // kj come from a table. Mode 2: anything else; every vector masked, computed per tap.
    const bool clean = sbase >= 0 && sbase + (kw - 1) * dw + NV * W <= Win;
    const bool edges = sbase + W >= 0 && sbase + (kw - 1) * dw + (NV - 1) * W <= Win && kw <= kMaxKwTable;
    typename L::Mask mfirst[kMaxKwTable], mlast[kMaxKwTable];
    if (!clean && edges)
        for (int kj = 0; kj < kw; ++kj) {
            mfirst[kj] = row_mask<V>(sbase + kj * dw, Win);
            mlast[kj] = row_mask<V>(sbase + kj * dw + (NV - 1) * W, Win);
        }
    // The next output row's one new input row (its last tap row): prefetch this block's columns of
    // it into L2, one channel per ci step (every channel row is its own short DRAM stream).
    const int ih_next = oh + 1 - ph + (kh - 1) * dh;
    const bool pf = ih_next >= 0 && ih_next < H;
    const int pf_len = std::min(NV * W, Win - c0);

    V acc[CO][NV];
#pragma GCC unroll 16
    for (int co = 0; co < CO; ++co)
#pragma GCC unroll 16
        for (int v = 0; v < NV; ++v) acc[co][v] = V::zero();
    // all kw taps of one input row (weights k0 .. k0+kw-1)
    auto taps = [&]<int M>(const float* row, int64_t k0) {
        for (int kj = 0; kj < kw; ++kj) {
            const float* p = row + sbase + kj * dw;  // may point before the row: masked lanes only
            V wv[CO];
#pragma GCC unroll 16
            for (int co = 0; co < CO; ++co) wv[co] = V::set1(wb[co][(k0 + kj) * MR]);
#pragma GCC unroll 16
            for (int v = 0; v < NV; ++v) {
                V xv;
                if (M == 0 || (M == 1 && v != 0 && v != NV - 1))
                    xv = V::load(p + v * W);
                else if (M == 1)
                    xv = L::load(p + v * W, v == 0 ? mfirst[kj] : mlast[kj]);
                else
                    xv = L::load(p + v * W, row_mask<V>(sbase + kj * dw + v * W, Win));
                if constexpr (CO > 1) in_reg(xv);
#pragma GCC unroll 16
                for (int co = 0; co < CO; ++co) acc[co][v] = fma(wv[co], xv, acc[co][v]);
            }
        }
    };
    for (int ci = 0; ci < cin; ++ci) {
        const float* xc = j.x + ci * HW;
        if (pf) {
            const float* p = xc + (int64_t)ih_next * Win + c0;
            for (int o = 0; o < pf_len; o += 16) __builtin_prefetch(p + o, 0, 2);
        }
        if (ci + 1 < cin)  // next channel's tap rows into L1 (too many strided rows for the L1 prefetcher)
            for (int ki = 0; ki < kh; ++ki) {
                const int ih = oh - ph + ki * dh;
                if (ih < 0 || ih >= H) continue;
                const float* p = xc + HW + (int64_t)ih * Win + c0;
                for (int o = 0; o < pf_len; o += 16) __builtin_prefetch(p + o, 0, 3);
            }
        for (int ki = 0; ki < kh; ++ki) {
            const int ih = oh - ph + ki * dh;
            if (ih < 0 || ih >= H) continue;  // whole tap row is padding: exact zero terms
            const float* row = xc + (int64_t)ih * Win;
            const int64_t k0 = ((int64_t)ci * kh + ki) * kw;
            if (clean)
                taps.template operator()<0>(row, k0);
            else if (edges)
                taps.template operator()<1>(row, k0);
            else
                taps.template operator()<2>(row, k0);
        }
    }
    const int64_t OHW = (int64_t)s.oh() * OW, o0 = (int64_t)oh * OW + c0;
#pragma GCC unroll 16
    for (int co = 0; co < CO; ++co) {
        const V bm = V::set1(j.bias ? j.bias[co] : 0.f);
        float* yo = j.y + co * OHW + o0;
        const float* ro = j.residual ? j.residual + co * OHW + o0 : nullptr;
#pragma GCC unroll 16
        for (int v = 0; v < NV; ++v) {
            const int l = std::clamp(OW - c0 - v * W, 0, W);
            if (l == 0) continue;
            V r = acc[co][v];
            if (j.bias) r = r + bm;
            if (ro) r = r + (l == W ? V::load(ro + v * W) : V::load_n(ro + v * W, l));
            if (j.act == Act::relu) r = max(r, V::zero());
            if (l == W)
                r.store(yo + v * W);
            else
                r.store_n(yo + v * W, l);
        }
    }
}

template <class V, int CO>
using BlockFn = void (*)(const Job&, int, int);

template <class V, int CO, int... I>
constexpr auto block_table(std::integer_sequence<int, I...>) {
    return std::array<BlockFn<V, CO>, sizeof...(I)>{&conv_block<V, CO, I + 1>...};
}

// y[n, :, oh, :] for every (n, oh): each row's columns in near-equal blocks of <= kNvMax vectors.
template <class V, int CO>
void conv_rows(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias, const float* residual,
               Act act, float* y) {
    constexpr int W = V::W, NV = kNvMax<V, CO>;
    static constexpr auto blocks = block_table<V, CO>(std::make_integer_sequence<int, NV>{});
    const Conv2dGeom& g = s.g;
    const int OH = s.oh(), OW = s.ow();
    const int64_t K = (int64_t)g.cin * g.kh * g.kw, rows = (int64_t)s.n * OH;
    const int64_t xs = (int64_t)g.cin * s.h * s.w, ys = (int64_t)CO * OH * OW;
    // The row's nvec vectors in nb blocks of near-equal size (a short tail block would have too
    // few FMA chains): the first `big` blocks get one vector more.
    const int nvec = (OW + W - 1) / W, nb = (nvec + NV - 1) / NV, base = nvec / nb, big = nvec % nb;
    const int nt = num_threads();
    // contiguous row ranges per thread: neighbouring rows share kh-1 of their input rows (cache)
    parallel_for_range(rows, (rows + nt - 1) / nt, [&](int64_t r0, int64_t r1) {
        for (int64_t r = r0; r < r1; ++r) {
            const int n = (int)(r / OH), oh = (int)(r % OH);
            const Job j{&s, x + n * xs, w.packed.data(), K, bias, residual ? residual + n * ys : nullptr, act,
                        y + n * ys};
            for (int b = 0, c0 = 0; b < nb; ++b) {
                const int nv = base + (b < big);
                blocks[nv - 1](j, oh, c0);
                c0 += nv * W;
            }
        }
    });
}

template <class V, int... I>
void by_cout(int cout, std::integer_sequence<int, I...>, const Conv2dShape& s, const float* x, const PackedConv& w,
             const float* bias, const float* residual, Act act, float* y) {
    ((cout == I + 1 ? conv_rows<V, I + 1>(s, x, w, bias, residual, act, y) : void()), ...);
}

}  // namespace

bool conv2d_small_cout_applies(const Conv2dGeom& g) {
    return g.groups == 1 && g.sh == 1 && g.sw == 1 && g.cout >= 1 && g.cout <= kConv2dSmallCoutThreshold;
}

void conv2d_small_cout_f32(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                           const float* residual, Act act, float* y) {
    const Conv2dGeom& g = s.g;
    assert(g.groups == 1 && g.sh == 1 && g.sw == 1 && g.cout >= 1 && g.cout <= kConv2dSmallCoutMax);
    assert(w.packed.defined());
    if (s.n <= 0 || s.oh() <= 0 || s.ow() <= 0) return;
    gk::dispatch(w.isa, [&]<class V>() {
        by_cout<V>(g.cout, std::make_integer_sequence<int, kConv2dSmallCoutMax>{}, s, x, w, bias, residual, act, y);
    });
}

}  // namespace p3d
