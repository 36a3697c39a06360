// Convolution: implicit GEMM over the shared micro-kernel (gemm_kernel.h), Winograd dispatch, and
// the naive twin. Per (image, group) the conv is C[cout_g, OH*OW] = W[cout_g, K] x B[K, OH*OW],
// K = cin_g*kh*kw, B[k, n] = x[ci, oh*sh - ph + ki*dh, ow*sw - pw + kj*dw] (k = (ci*kh + ki)*kw + kj,
// n = oh*OW + ow). B is never materialised: each job packs one K-block x column-block of it into
// its thread's scratch (a plain row copy for 1x1 stride-1 convs), right before using it.
#include "engine/kernels/conv2d.h"

#include <cstring>

#include "engine/check.h"
#include "engine/kernels/conv2d_grid.h"
#include "engine/kernels/conv2d_phased.h"
#include "engine/kernels/conv2d_small.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/winograd.h"
#include "engine/parallel.h"

namespace p3d {

template <class V>
static Tensor pack_conv_a(const Conv2dGeom& g, const float* w) {
    constexpr int MR = gk::Cfg<V>::MR;
    const int opg = g.cout / g.groups;
    const int64_t K = (int64_t)(g.cin / g.groups) * g.kh * g.kw;
    const int64_t npan = (opg + MR - 1) / MR;
    Tensor t = Tensor::zeros({(int64_t)g.groups * npan * std::max<int64_t>(K, 1) * MR});
    float* d = t.data();
    for (int gr = 0; gr < g.groups; ++gr)
        for (int64_t p = 0; p < npan; ++p)
            for (int i = 0; i < MR; ++i) {
                const int64_t co = (int64_t)gr * opg + p * MR + i;
                if (p * MR + i >= opg) break;
                float* dp = d + ((int64_t)gr * npan + p) * K * MR + i;
                for (int64_t k = 0; k < K; ++k) dp[k * MR] = w[co * K + k];
            }
    return t;
}

// [groups][npan][MR rows][ceil(K/2)] bf16 pairs of the weights (rows past cout_g: zeros).
static Tensor pack_conv_a_bf16(const Conv2dGeom& g, const float* w) {
    constexpr int MR = gkb::MR;
    const int opg = g.cout / g.groups;
    const int64_t K = (int64_t)(g.cin / g.groups) * g.kh * g.kw, kpt = (K + 1) / 2;
    const int64_t npan = (opg + MR - 1) / MR;
    Tensor t = Tensor::zeros({(int64_t)g.groups * npan * MR * std::max<int64_t>(kpt, 1)});
    uint32_t* d = reinterpret_cast<uint32_t*>(t.data());
    for (int gr = 0; gr < g.groups; ++gr)
        for (int o = 0; o < opg; ++o) {
            const float* src = w + ((int64_t)gr * opg + o) * K;
            uint32_t* dr = d + (((int64_t)gr * npan + o / MR) * MR + o % MR) * kpt;
            for (int64_t k = 0; k < K; k += 2)
                dr[k / 2] = (uint32_t)bf16_bits(src[k]) | ((uint32_t)(k + 1 < K ? bf16_bits(src[k + 1]) : 0) << 16);
        }
    return t;
}

bool conv2d_bf16_pays(const Conv2dGeom& g) {
    // The bf16 path packs B (pairs; im2col for kxk) per job, where the fp32 phased path reads a
    // kxk input in place: measured (2 threads, Zen 5, fp32 / bf16 ms) the 7x7/2 stems 3 > 64 and
    // 6 > 64 at 864x1536 16.6 / 24.0 and 36.1 / 43.3, the 3x3 512 > 18 at 54x96 3.3 / 6.3, while
    // 3x3/2 64 > 64 at 432x768 29.2 / 23.4 and 128 > 128 at 216x384 21.0 / 14.6; small-cout convs
    // keep their own path (conv2d_small.cpp).
    if (conv2d_small_cout_applies(g)) return false;
    if (g.kh == 1 && g.kw == 1) return true;
    return g.cin / g.groups >= 16 && g.cout / g.groups >= 32;
}

PackedConv conv2d_pack(const Conv2dGeom& g, const float* w, KernelIsa isa, WinoMode wino, WinoWeights store, int wino_tile,
                       Precision prec) {
    P3D_CHECK(g.cin > 0 && g.cout > 0 && g.groups > 0 && g.cin % g.groups == 0 && g.cout % g.groups == 0 &&
                  g.kh > 0 && g.kw > 0 && g.sh > 0 && g.sw > 0 && g.dh > 0 && g.dw > 0 && g.ph >= 0 && g.pw >= 0,
              "bad conv geometry");
    P3D_CHECK(wino_tile == 0 || wino_tile == 4 || wino_tile == 6, "winograd tile must be 4 or 6");
    PackedConv p;
    p.g = g;
    p.isa = resolve_isa(isa);
    p.wino_mode = wino;
    p.store = store;
    p.wino_tile = wino_tile ? wino_tile : winograd_choose_tile(g);
    // No copy of the original weights is kept (memory: peak RSS is a target). U is derived from
    // the direct panels, so per-call and stored U are the same numbers.
    p.wino_ok = store != WinoWeights::none && wino != WinoMode::never && winograd_qualifies(g) &&
                (wino == WinoMode::always || winograd_pays_channels(g));
    // bf16: a dilated 3x3 runs the bf16 direct GEMM instead. Its Winograd tiles hold one phase's
    // outputs, part empty, and it only beats the fp32 direct conv by 0.57-0.75x (ASPP, 512 ch @
    // 54x96, dilation 6-18), while bf16 direct is ~0.59x (2 threads, Zen 5: Winograd d6 / d12 / d18
    // 30.2 / 41.0 / 47.0 ms, bf16 direct 34.3 ms; in the Pro3D frame, cold, 39.7 / 52.5 / 61.9 ms).
    if (prec == Precision::bf16 && wino != WinoMode::always && g.dh > 1) p.wino_ok = false;
    if (prec == Precision::bf16 && !p.wino_ok && !conv2d_small_cout_applies(g)) {
        p.bf16 = true;
        p.packed = pack_conv_a_bf16(g, w);
        return p;
    }
    gk::dispatch(p.isa, [&]<class V>() { p.packed = pack_conv_a<V>(g, w); });
    if (p.wino_ok && (store == WinoWeights::stored || store == WinoWeights::both)) {
        p.wino = winograd_pack(p);
        if (store == WinoWeights::stored) p.packed = Tensor();
    }
    return p;
}

// Copies `len` columns starting at column `col` of one packed B row (k fixed) from src (stride
// `st`; null = zeros). Row layout: panel p = col / NR at drow + p * pstride, lane col % NR.
template <int NR>
static inline void put_run(float* drow, int64_t pstride, int col, int len, const float* src, int st) {
    while (len > 0) {
        const int p = col / NR, l = col % NR, run = std::min(len, NR - l);
        float* d = drow + p * pstride + l;
        if (src && st == 1 && run == NR) {  // whole panel row: fixed-size copy (vectorised)
            std::memcpy(d, src, NR * sizeof(float));
            src += NR;
#ifdef P3D_HAVE_VEC512
        } else if (NR == 32 && src && st == 2 && run == NR) {
            // stride-2 panel row: even lanes of src[0..62] via two 2-source permutes (the last
            // load is masked to 15 lanes, so nothing past src[62] is touched)
            const __m512i ev = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
            const __m512 a0 = _mm512_loadu_ps(src), a1 = _mm512_loadu_ps(src + 16), a2 = _mm512_loadu_ps(src + 32);
            const __m512 a3 = _mm512_maskz_loadu_ps(0x7fff, src + 48);
            _mm512_storeu_ps(d, _mm512_permutex2var_ps(a0, ev, a1));
            _mm512_storeu_ps(d + 16, _mm512_permutex2var_ps(a2, ev, a3));
            src += 2 * NR;
#endif
#ifdef P3D_HAVE_VECNEON
        } else if (NR == 12 && src && st == 2 && run == NR) {
            // stride-2 panel row: even lanes of src[0..22]: two de-interleaving loads (LD2) for
            // src[0..15], then (16, 18, 20, 22) from src[16..19] and src[19..22] (nothing past
            // src[22] is touched); a copy, so the plain loop's values
            const float32x4_t e0 = vld2q_f32(src).val[0], e1 = vld2q_f32(src + 8).val[0];
            const float32x4_t lo = vld1q_f32(src + 16), hi = vld1q_f32(src + 19);
            vst1q_f32(d, e0);
            vst1q_f32(d + 4, e1);
            vst1q_f32(d + 8, vuzp1q_f32(lo, vextq_f32(hi, hi, 1)));
            src += 2 * NR;
#endif
        } else if (!src) {
            for (int t = 0; t < run; ++t) d[t] = 0.f;
        } else if (st == 1) {
            for (int t = 0; t < run; ++t) d[t] = src[t];
            src += run;
        } else {
            for (int t = 0; t < run; ++t) d[t] = src[(int64_t)t * st];
            src += (int64_t)run * st;
        }
        col += run;
        len -= run;
    }
}

static inline bool conv_is_plain_1x1(const Conv2dGeom& g) {
    return g.kh == 1 && g.kw == 1 && g.sh == 1 && g.sw == 1 && g.ph == 0 && g.pw == 0;
}

// Points the prefetch stream at the input that rows [k0, k0+kc) x columns [n0, n0+nb) of B read:
// for a 1x1 stride-1 conv each K row is its own DRAM stream (far more than the hardware
// prefetchers track); otherwise, per input channel, the rows its taps read.
static void prefetch_block(const Conv2dShape& s, const float* xg, int64_t n0, int nb, int64_t k0, int kc,
                           gk::PfWalk& pw) {
    const Conv2dGeom& g = s.g;
    const int khw = g.kh * g.kw, OW = s.ow();
    const int64_t HW = (int64_t)s.h * s.w;
    if (kc <= 0 || nb <= 0) return pw.set(nullptr, nullptr, 0, 0, 0);
    if (conv_is_plain_1x1(g)) return pw.set(xg + k0 * HW + n0, nullptr, HW, kc, nb);
    const int oh0 = (int)(n0 / OW), oh1 = (int)((n0 + nb - 1) / OW);
    const int64_t c0 = k0 / khw, c1 = (k0 + kc - 1) / khw;
    if ((g.kh - 1) * g.dh < g.sh) {  // the taps skip input rows: only the rows read, one run each
        const int ih = oh0 * g.sh - g.ph;
        const int r0 = std::max(0, (-ih + g.sh - 1) / g.sh), r1 = std::min(oh1 - oh0 + 1, (s.h - 1 - ih) / g.sh + 1);
        return pw.set(xg + c0 * HW + (int64_t)(ih + r0 * g.sh) * s.w, nullptr, HW, (int)(c1 - c0 + 1),
                      (g.kh - 1) * g.dh * s.w + s.w, std::max(0, r1 - r0), (int64_t)g.sh * s.w);
    }
    const int ih0 = std::max(0, oh0 * g.sh - g.ph);
    const int ih1 = std::min(s.h - 1, oh1 * g.sh - g.ph + (g.kh - 1) * g.dh);
    pw.set(xg + c0 * HW + (int64_t)ih0 * s.w, nullptr, HW, (int)(c1 - c0 + 1), std::max(0, ih1 - ih0 + 1) * s.w);
}

// Packs B[k0:k0+kc, n0:n0+nb] (see top) into [ceil(nb/NR)][kc][NR] panels, zero-padded.
template <class V>
static void pack_im2col(const Conv2dShape& s, const float* xg, int64_t n0, int nb, int64_t k0, int kc, float* dst) {
    constexpr int NR = gk::Cfg<V>::NV * V::W;
    const Conv2dGeom& g = s.g;
    const int OW = s.ow(), H = s.h, W = s.w, khw = g.kh * g.kw;
    const int64_t HW = (int64_t)H * W, pstride = (int64_t)kc * NR;
    const int nbp = (nb + NR - 1) / NR * NR;
    const bool plain = conv_is_plain_1x1(g);
    if (plain) {
        for (int kk = 0; kk < kc; ++kk) {
            float* drow = dst + kk * NR;
            put_run<NR>(drow, pstride, 0, nb, xg + (k0 + kk) * HW + n0, 1);
            if (nbp > nb) put_run<NR>(drow, pstride, nb, nbp - nb, nullptr, 0);
        }
        return;
    }
    // Valid output columns t of a segment starting at output column ow0 for kernel column kj:
    // 0 <= ow0*sw - pw + kj*dw + t*sw < W.
    const int oh_first = (int)(n0 / OW), ow_first = (int)(n0 % OW);
    auto range = [&](int ow0, int kj, int& lo, int& hi) {
        const int iw0 = ow0 * g.sw - g.pw + kj * g.dw;
        lo = iw0 >= 0 ? 0 : (-iw0 + g.sw - 1) / g.sw;
        hi = iw0 >= W ? 0 : (W - iw0 + g.sw - 1) / g.sw;
    };
    int ci = (int)(k0 / khw), ki = (int)(k0 % khw) / g.kw, kj = (int)(k0 % khw) % g.kw;
    for (int kk = 0; kk < kc; ++kk) {
        const float* xc = xg + ci * HW;
        float* drow = dst + kk * NR;
        int j = 0, oh = oh_first, ow = ow_first;
        while (j < nb) {
            const int seg = std::min(OW - ow, nb - j);
            const int ih = oh * g.sh - g.ph + ki * g.dh;
            if (ih < 0 || ih >= H) {
                put_run<NR>(drow, pstride, j, seg, nullptr, 0);
            } else {
                int lo, hi;
                range(ow, kj, lo, hi);
                lo = std::min(lo, seg);
                hi = std::clamp(hi, lo, seg);
                const int iw0 = ow * g.sw - g.pw + kj * g.dw;
                put_run<NR>(drow, pstride, j, lo, nullptr, 0);
                put_run<NR>(drow, pstride, j + lo, hi - lo, xc + (int64_t)ih * W + iw0 + lo * g.sw, g.sw);
                put_run<NR>(drow, pstride, j + hi, seg - hi, nullptr, 0);
            }
            j += seg;
            ow = 0;
            ++oh;
        }
        if (nbp > nb) put_run<NR>(drow, pstride, nb, nbp - nb, nullptr, 0);
        if (++kj == g.kw) {  // next k = (ci*kh + ki)*kw + kj
            kj = 0;
            if (++ki == g.kh) ki = 0, ++ci;
        }
    }
}

int conv2d_kblock(const Conv2dShape& s) {
    const int64_t K = (int64_t)(s.g.cin / s.g.groups) * s.g.kh * s.g.kw;
    return conv_is_plain_1x1(s.g) || conv2d_phased_applies(s) ? gk::kblock_in_place(K) : gk::kblock(K);
}

template <class V>
static void conv_implicit_gemm(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                               const float* residual, Act act, float* y, Arena& scratch) {
    constexpr int MR = gk::Cfg<V>::MR, NR = gk::Cfg<V>::NV * V::W;
    const Conv2dGeom& g = s.g;
    const int opg = g.cout / g.groups, cpg = g.cin / g.groups;
    const int64_t K = (int64_t)cpg * g.kh * g.kw, N = (int64_t)s.oh() * s.ow(), HW = (int64_t)s.h * s.w;
    const int64_t npan = (opg + MR - 1) / MR;
    const int64_t nt = num_threads(), outer = (int64_t)s.n * g.groups;
    const gk::ConvGrid grid(outer, N, npan, MR, NR, nt);  // conv2d_grid.h: fixed sums, any thread count
    const int64_t jm = grid.jm, jn = grid.jn;
    const bool plain = conv_is_plain_1x1(g);
    const int kcb = conv2d_kblock(s);
    const bool b_outer = gk::b_outer_pays(kcb, grid.rows_max());
    const int64_t bfl = (int64_t)kcb * grid.pmax() * NR;
    Tensor scr = scratch.alloc({nt * bfl});  // before the parallel region: Arena is not thread-safe
    float* scr0 = scr.data();
    const float* apk = w.packed.data();
    auto col0 = [&](int64_t c) { return grid.col0(c); };
    parallel_for(outer * jm * jn, [&](int64_t job) {
        const int64_t ng = job / (jm * jn), rest = job % (jm * jn), mi = rest / jn, ci = rest % jn;
        const int n = (int)(ng / g.groups), gr = (int)(ng % g.groups);
        const int64_t m0 = grid.row0(mi, opg), m1 = grid.row0(mi + 1, opg);
        const int64_t n0 = col0(ci), n1 = col0(ci + 1);
        const int64_t nn0 = col0(ci + 1), nn1 = ci + 1 < jn ? col0(ci + 2) : nn0;  // the next job's columns
        const float* xg = x + ((int64_t)n * g.cin + (int64_t)gr * cpg) * HW;
        const int64_t coff = ((int64_t)n * g.cout + (int64_t)gr * opg) * N;
        const float* ag = apk + (int64_t)gr * npan * K * MR;
        gk::Epi e;
        e.bias_m = bias ? bias + (int64_t)gr * opg : nullptr;
        e.res = residual ? residual + coff : nullptr;
        e.ldr = N;
        e.act = act;
        auto get_a = [&](int64_t m, int, int64_t k0, int, float*) { return ag + ((m / MR) * K + k0) * MR; };
        // The next pack (or in-place read) of this thread: the next K-block, else the next
        // column block (jobs are statically split into contiguous ranges, so that is usually this
        // thread's next job); the kernel calls of this block prefetch its input, a line per k.
        gk::PfWalk pw;
        const bool pf_weights = gk::conv_prefetch_weights(m1 - m0, K);
        auto next_block = [&](int64_t nn, int nbb, int64_t k0, int kc) {
            int64_t pk0 = k0 + kc, pn0 = nn;
            int pnb = nbb;
            if (pk0 >= K) pk0 = 0, pn0 = nn0, pnb = (int)(nn1 - nn0);
            const int pkc = (int)std::min<int64_t>(kcb, K - pk0);
            prefetch_block(s, xg, pn0, pnb, pk0, pkc, pw);
            if (pf_weights && pnb > 0) pw.then(ag + ((m0 / MR) * K + pk0) * MR, K * MR, (int)((m1 - m0 + MR - 1) / MR), pkc * MR);
        };
        if (m1 <= m0 || n1 <= n0) return;
        float* bscr = scr0 + thread_index() * bfl;
        // 1x1 stride-1 convs read B = x in place (row k = channel k, ldb = H*W): no copy. Not for
        // a block whose last panel is partial: the kernel reads whole NR-float rows.
        if (plain && (n1 - n0) % NR == 0) {
            auto get_b = [&](int64_t nn, int nbb, int64_t k0, int kc, float*) {
                next_block(nn, nbb, k0, kc);
                return gk::BView{xg + k0 * HW + nn, HW};
            };
            gk::macro_tile_ordered<V>(b_outer, m0, m1, n0, n1, K, kcb, get_a, get_b, y + coff, N, e, nullptr, bscr, &pw);
        } else {
            auto get_b = [&](int64_t nn, int nbb, int64_t k0, int kc, float* sp) {
                next_block(nn, nbb, k0, kc);
                pack_im2col<V>(s, xg, nn, nbb, k0, kc, sp);
                return (const float*)sp;
            };
            gk::macro_tile<V>(m0, m1, n0, n1, K, kcb, get_a, get_b, y + coff, N, e, nullptr, bscr, &pw);
        }
    });
}

// The implicit GEMM in bf16 (PackedConv::bf16): the fp32 path's job grid; per K-block (even
// length: pairs stay global) B's block is gathered (a 1x1 stride-1 conv reads x's rows, others the
// fp32 im2col panels of the build's kernel family) and converted to bf16 pair panels.
template <class V>
static void conv_implicit_gemm_bf16(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                                    const float* residual, Act act, float* y, Arena& scratch) {
    constexpr int MR = gkb::MR, NR = gkb::NR, NRV = gk::Cfg<V>::NV * V::W;
    const Conv2dGeom& g = s.g;
    const int opg = g.cout / g.groups, cpg = g.cin / g.groups;
    const int64_t K = (int64_t)cpg * g.kh * g.kw, N = (int64_t)s.oh() * s.ow(), HW = (int64_t)s.h * s.w;
    const int64_t npan = (opg + MR - 1) / MR, kpt = (K + 1) / 2;
    const int64_t nt = num_threads(), outer = (int64_t)s.n * g.groups;
    const gk::ConvGrid grid(outer, N, npan, MR, NR, nt);
    const int64_t jm = grid.jm, jn = grid.jn;
    const bool plain = conv_is_plain_1x1(g);
    const int kcb = gemm_bf16_kblock(K);
    const int64_t ncols = grid.pmax() * NR;  // the widest column block
    const int64_t ffl = plain ? 0 : (int64_t)kcb * ((ncols + NRV - 1) / NRV * NRV), pfl = (int64_t)(kcb + 1) / 2 * ncols;
    Tensor scr = scratch.alloc({nt * (ffl + pfl)});  // before the parallel region: Arena is not thread-safe
    const uint32_t* apk = reinterpret_cast<const uint32_t*>(w.packed.data());
    parallel_for(outer * jm * jn, [&](int64_t job) {
        const int64_t ng = job / (jm * jn), rest = job % (jm * jn), mi = rest / jn, ci = rest % jn;
        const int n = (int)(ng / g.groups), gr = (int)(ng % g.groups);
        const int64_t m0 = grid.row0(mi, opg), m1 = grid.row0(mi + 1, opg);
        const int64_t n0 = grid.col0(ci), n1 = grid.col0(ci + 1);
        const int64_t nn0 = n1, nn1 = ci + 1 < jn ? grid.col0(ci + 2) : nn0;  // the next job's columns
        if (m1 <= m0 || n1 <= n0) return;
        const int nb = (int)(n1 - n0);
        const float* xg = x + ((int64_t)n * g.cin + (int64_t)gr * cpg) * HW;
        const int64_t coff = ((int64_t)n * g.cout + (int64_t)gr * opg) * N;
        float* fs = scr.data() + thread_index() * (ffl + pfl);
        uint32_t* bp = reinterpret_cast<uint32_t*>(fs + ffl);
        gk::Epi e;
        e.bias_m = bias ? bias + (int64_t)gr * opg : nullptr;
        e.res = residual ? residual + coff : nullptr;
        e.ldr = N;
        e.act = act;
        for (int64_t k0 = 0; k0 < std::max<int64_t>(K, 1); k0 += kcb) {
            const int kc = (int)std::min<int64_t>(kcb, K - k0), kp = (kc + 1) / 2;
            const bool first = k0 == 0, last = k0 + kcb >= K;
            if (plain) {
                gkb::pack_b_pairs(xg + k0 * HW, HW, n0, nb, kc, bp);
            } else {
                pack_im2col<V>(s, xg, n0, nb, k0, kc, fs);  // [ceil(nb/NRV)][kc][NRV]
                for (int p = 0; p < (nb + NR - 1) / NR; ++p) {
                    if constexpr (NRV == NR) {
                        gkb::pack_b_pairs(fs + (int64_t)p * kc * NR, NR, 0, std::min(NR, nb - p * NR), kc, bp + (int64_t)p * kp * NR);
                    } else {  // re-panel the family's NRV-wide panels to NR columns (fp32), then pair
                        float tmp[2 * NR];
                        for (int q = 0; q < kp; ++q) {
                            for (int r = 0; r < 2; ++r)
                                for (int j = 0; j < NR; ++j) {
                                    const int col = p * NR + j, k = 2 * q + r;
                                    tmp[r * NR + j] = col < nb && k < kc ? fs[(int64_t)(col / NRV) * kc * NRV + k * NRV + col % NRV] : 0.f;
                                }
                            gkb::pack_b_pairs(tmp, NR, 0, NR, std::min(2, kc - 2 * q), bp + ((int64_t)p * kp + q) * NR);
                        }
                    }
                }
            }
            // 1x1 stride-1: the input of this thread's next block (the next K-block, else the
            // next job's columns, as the fp32 path's stream) is prefetched by the kernel calls a
            // line per k pair, ending by 3/4 of this block's pair steps, so its conversion does
            // not wait on memory (measured on ResNet's layer1 1x1s: 8-12 % faster; the im2col
            // convs' streams made the strided and stem convs slower, so they have none).
            gk::PfWalk pw;
            if (plain && k0 + kcb < K)
                prefetch_block(s, xg, n0, nb, k0 + kcb, (int)std::min<int64_t>(kcb, K - k0 - kcb), pw);
            else if (plain)
                prefetch_block(s, xg, nn0, (int)(nn1 - nn0), 0, (int)std::min<int64_t>(kcb, K), pw);
            const int64_t steps = ((m1 - m0 + MR - 1) / MR) * ((nb + NR - 1) / NR) * kp;
            pw.delay = std::max<int64_t>(0, steps * 3 / 4 - pw.lines());
            for (int64_t m = m0; m < m1; m += MR) {
                const int mr = (int)std::min<int64_t>(MR, m1 - m);
                const uint32_t* a = apk + (((int64_t)gr * npan + m / MR) * MR) * kpt + k0 / 2;
                for (int64_t c = n0; c < n1; c += NR)
                    gkb::ukernel(mr, kp, a, kpt, bp + (c - n0) / NR * kp * NR, y + coff + m * N + c, N,
                                 (int)std::min<int64_t>(NR, n1 - c), first, last, e, m, c, &pw);
            }
        }
    });
}

bool conv2d_uses_winograd(const Conv2dShape& s, const PackedConv& w, bool exact) {
    if (exact || !w.wino_ok) return false;
    if (w.wino_mode == WinoMode::always || !w.packed.defined()) return true;  // Winograd-only weights
    return winograd_pays(s, w.wino_tile);
}

bool conv2d_residual_in_place_ok(const Conv2dShape& s, const PackedConv& w, bool exact) {
    if (conv2d_uses_winograd(s, w, exact)) return true;
    if (w.bf16) return gemm_bf16_kblock((int64_t)(s.g.cin / s.g.groups) * s.g.kh * s.g.kw) >= (int64_t)(s.g.cin / s.g.groups) * s.g.kh * s.g.kw;
    if (conv2d_small_cout_applies(s.g)) return false;  // not needed there (no residual blocks so thin)
    if (conv2d_phased_applies(s)) return conv2d_phased_in_place_ok(s, w.isa);
    const int64_t K = (int64_t)(s.g.cin / s.g.groups) * s.g.kh * s.g.kw;
    return conv2d_kblock(s) >= K;
}

void conv2d_nchw_f32(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                     const float* residual, Act act, float* y, Arena& scratch, bool exact) {
    if (s.n <= 0 || s.oh() <= 0 || s.ow() <= 0) return;
    if (conv2d_uses_winograd(s, w, exact)) {
        if (w.wino.defined()) {
            conv2d_winograd(s, x, w, w.wino.data(), bias, residual, act, y, scratch);
        } else {  // per_call: this conv's U lives in scratch for the call only
            Tensor u = scratch.alloc({winograd_u_floats(w)});
            winograd_build_u(w, u.data());
            conv2d_winograd(s, x, w, u.data(), bias, residual, act, y, scratch);
        }
        return;
    }
    P3D_CHECK(w.packed.defined(), "conv ", s.g.cin, "->", s.g.cout,
              ": the exact (direct) path was asked for, but the weights were loaded Winograd-only; load with exact");
    if (w.bf16) {
        gk::dispatch(w.isa, [&]<class V>() { conv_implicit_gemm_bf16<V>(s, x, w, bias, residual, act, y, scratch); });
        return;
    }
    if (conv2d_small_cout_applies(s.g)) {  // bit-identical to the implicit GEMM, so also under exact
        conv2d_small_cout_f32(s, x, w, bias, residual, act, y);
        return;
    }
    if (conv2d_phased_applies(s)) {  // bit-identical to the implicit GEMM, so also under exact
        conv2d_phased_f32(s, x, w, bias, residual, act, y, scratch);
        return;
    }
    gk::dispatch(w.isa, [&]<class V>() { conv_implicit_gemm<V>(s, x, w, bias, residual, act, y, scratch); });
}

void conv2d_implicit_gemm_f32(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                              const float* residual, Act act, float* y, Arena& scratch) {
    if (s.n <= 0 || s.oh() <= 0 || s.ow() <= 0) return;
    P3D_CHECK(w.packed.defined(), "conv: no direct panels (Winograd-only weights)");
    if (w.bf16) {
        gk::dispatch(w.isa, [&]<class V>() { conv_implicit_gemm_bf16<V>(s, x, w, bias, residual, act, y, scratch); });
        return;
    }
    gk::dispatch(w.isa, [&]<class V>() { conv_implicit_gemm<V>(s, x, w, bias, residual, act, y, scratch); });
}

// Naive loop for one output channel of one image (summation order: ci, i, j).
static void conv_one_channel(const Conv2dShape& s, const float* x, const float* w, const float* bias,
                             const float* residual, Act act, float* y, int n, int co) {
    const Conv2dGeom& g = s.g;
    const int OH = s.oh(), OW = s.ow();
    const int cpg = g.cin / g.groups, opg = g.cout / g.groups, grp = co / opg;
    float* yo = y + ((int64_t)n * g.cout + co) * OH * OW;
    for (int oh = 0; oh < OH; ++oh)
        for (int ow = 0; ow < OW; ++ow) {
            float acc = 0.f;
            for (int c = 0; c < cpg; ++c) {
                const float* xc = x + ((int64_t)n * g.cin + grp * cpg + c) * s.h * s.w;
                const float* wc = w + ((int64_t)co * cpg + c) * g.kh * g.kw;
                for (int i = 0; i < g.kh; ++i) {
                    int ih = oh * g.sh - g.ph + i * g.dh;
                    if (ih < 0 || ih >= s.h) continue;
                    for (int j = 0; j < g.kw; ++j) {
                        int iw = ow * g.sw - g.pw + j * g.dw;
                        if (iw < 0 || iw >= s.w) continue;
                        acc += wc[i * g.kw + j] * xc[(int64_t)ih * s.w + iw];
                    }
                }
            }
            int64_t o = (int64_t)oh * OW + ow;
            float v = acc + (bias ? bias[co] : 0.f);
            if (residual) v += residual[((int64_t)n * g.cout + co) * OH * OW + o];
            yo[o] = apply_act(v, act);
        }
}

void conv2d_nchw_f32_ref(const Conv2dShape& s, const float* x, const float* w, const float* bias,
                         const float* residual, Act act, float* y) {
    for (int n = 0; n < s.n; ++n)
        for (int co = 0; co < s.g.cout; ++co) conv_one_channel(s, x, w, bias, residual, act, y, n, co);
}

void conv2d_nchw_bf16_ref(const Conv2dShape& s, const float* x, const float* w, const float* bias,
                          const float* residual, Act act, float* y) {
    const Conv2dGeom& g = s.g;
    const int OH = s.oh(), OW = s.ow(), opg = g.cout / g.groups, cpg = g.cin / g.groups;
    const int64_t K = (int64_t)cpg * g.kh * g.kw;
    for (int n = 0; n < s.n; ++n)
        for (int co = 0; co < g.cout; ++co) {
            const int gr = co / opg;
            for (int oh = 0; oh < OH; ++oh)
                for (int ow = 0; ow < OW; ++ow) {
                    auto xv = [&](int64_t k) -> uint16_t {  // B[k, n] of the implicit GEMM
                        if (k >= K) return 0;
                        const int ci = (int)(k / (g.kh * g.kw)), i = (int)(k / g.kw % g.kh), j = (int)(k % g.kw);
                        const int ih = oh * g.sh - g.ph + i * g.dh, iw = ow * g.sw - g.pw + j * g.dw;
                        if (ih < 0 || ih >= s.h || iw < 0 || iw >= s.w) return 0;
                        return bf16_bits(x[(((int64_t)n * g.cin + gr * cpg + ci) * s.h + ih) * s.w + iw]);
                    };
                    auto wv = [&](int64_t k) -> uint16_t { return k < K ? bf16_bits(w[co * K + k]) : 0; };
                    float acc = 0.f;
                    for (int64_t k = 0; k < K; k += 2) acc = bf16_dot2(acc, wv(k), wv(k + 1), xv(k), xv(k + 1));
                    const int64_t o = (((int64_t)n * g.cout + co) * OH + oh) * OW + ow;
                    if (bias) acc = acc + bias[co];
                    if (residual) acc = acc + residual[o];
                    if (act == Act::relu) acc = acc > 0.f ? acc : 0.f;
                    y[o] = acc;
                }
        }
}

}  // namespace p3d
