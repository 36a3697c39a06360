// fp16 FMA convolution (conv2d_f16_neon.h). Compiled only for FEAT_FP16 targets.
//   y[n,co,p] = act(sum_c float(sum_{k in chunk c} w16[co,k] x16[k,p]) + bias[co] + res[n,co,p])
// Job grid as the fp32 implicit GEMM's: (image, group) x 64-row x 128-column blocks (halved until
// every thread has a few jobs); per 512-deep k-block the job's im2col columns are gathered from x
// and rounded to fp16 into [ceil(nb/8)][kc][8] panels (thread scratch), then each 8x8 tile runs
// gemm_f16_tile.h's register tile against the weight panel [K][8]. Between k-blocks the fp32 totals
// go through y exactly; bias, residual and act are applied once, after the last block.
#include "engine/kernels/conv2d_f16_neon.h"

#if defined(P3D_HAVE_GEMM_F16)
#include <arm_fp16.h>
#include <arm_neon.h>

#include <algorithm>
#include <cstring>

#include "engine/check.h"
#include "engine/kernels/gemm_f16_tile.h"
#include "engine/parallel.h"

namespace p3d {
namespace {

using gkh::MR;
using gkh::NR;
constexpr int KB = 512;         // k-block, a multiple of the chunk
constexpr int64_t NBMAX = 128;  // widest column block of a job (multiple of NR)

bool plain_1x1(const Conv2dGeom& g) { return g.kh == 1 && g.kw == 1 && g.sh == 1 && g.sw == 1 && g.ph == 0 && g.pw == 0; }

// Columns [p0, p0+nb) x k [k0, k0+kc) of one (image, group)'s im2col matrix (xg: its first input
// channel) as fp16 panels [ceil(nb/8)][kc][8] (FCVT, nearest even; taps outside the image and
// columns past nb are 0).
void pack_b(const Conv2dShape& s, const float* xg, int64_t p0, int nb, int64_t k0, int kc, float16_t* dst) {
    const Conv2dGeom& g = s.g;
    const int OW = s.ow(), H = s.h, W = s.w, khw = g.kh * g.kw;
    const int64_t HW = (int64_t)H * W;
    const int np = (nb + NR - 1) / NR;
    const bool plain = plain_1x1(g);
    for (int kk = 0; kk < kc; ++kk) {
        const int64_t k = k0 + kk;
        const int ci = (int)(k / khw), r = (int)(k % khw), ki = r / g.kw, kj = r % g.kw;
        const float* xc = xg + ci * HW;
        for (int q = 0; q < np; ++q) {
            float16_t* d = dst + ((int64_t)q * kc + kk) * NR;
            const int64_t c0 = p0 + (int64_t)q * NR;
            const int len = std::min(NR, nb - q * NR);
            if (plain) {
                for (int j = 0; j < len; ++j) d[j] = (float16_t)xc[c0 + j];
            } else {
                int oh = (int)(c0 / OW), ow = (int)(c0 % OW);
                for (int j = 0; j < len; ++j) {
                    const int ih = oh * g.sh - g.ph + ki * g.dh, iw = ow * g.sw - g.pw + kj * g.dw;
                    d[j] = ih >= 0 && ih < H && iw >= 0 && iw < W ? (float16_t)xc[(int64_t)ih * W + iw] : (float16_t)0.f;
                    if (++ow == OW) ow = 0, ++oh;
                }
            }
            for (int j = len; j < NR; ++j) d[j] = (float16_t)0.f;
        }
    }
}

}  // namespace

PackedConvH conv2d_pack_h(const Conv2dGeom& g, const float* w) {
    P3D_CHECK(g.cin > 0 && g.cout > 0 && g.groups > 0 && g.cin % g.groups == 0 && g.cout % g.groups == 0,
              "conv2d_pack_h: bad conv geometry");
    PackedConvH p;
    p.g = g;
    const int opg = g.cout / g.groups;
    const int64_t K = (int64_t)(g.cin / g.groups) * g.kh * g.kw, npan = (opg + MR - 1) / MR;
    p.K = K;
    const int64_t n = g.groups * npan * K * MR;
    p.panels = Tensor::empty({std::max<int64_t>((n + 1) / 2, 1)});
    uint16_t* d = reinterpret_cast<uint16_t*>(p.panels.data());
    for (int gr = 0; gr < g.groups; ++gr)
        for (int64_t q = 0; q < npan; ++q)
            for (int64_t k = 0; k < K; ++k)
                for (int i = 0; i < MR; ++i) {
                    const int64_t row = q * MR + i;
                    d[((gr * npan + q) * K + k) * MR + i] = row < opg ? gkh::weight_bits(w[(gr * opg + row) * K + k]) : 0;
                }
    if (n % 2) d[n] = 0;
    return p;
}

void conv2d_nchw_f16(const Conv2dShape& s, const float* x, const PackedConvH& w, const float* bias,
                     const float* residual, Act act, float* y, Arena& scratch) {
    const Conv2dGeom& g = s.g;
    const int opg = g.cout / g.groups, cpg = g.cin / g.groups;
    const int64_t K = w.K, N = (int64_t)s.oh() * s.ow(), HW = (int64_t)s.h * s.w;
    P3D_CHECK(K == (int64_t)cpg * g.kh * g.kw && w.g.cout == g.cout && w.g.groups == g.groups,
              "conv2d_nchw_f16: weights packed for another geometry");
    if (s.n <= 0 || N <= 0) return;
    const int64_t npan = (opg + MR - 1) / MR, outer = (int64_t)s.n * g.groups, nt = num_threads();
    int64_t mb = MR * 8, nb = NBMAX;
    auto jobs = [&] { return outer * ((opg + mb - 1) / mb) * ((N + nb - 1) / nb); };
    while (jobs() < 4 * nt && (mb > MR || nb > NR)) {
        if (nb > NR && (nb >= mb || mb <= MR)) nb = std::max<int64_t>(NR, nb / 2 / NR * NR);
        else mb = std::max<int64_t>(MR, mb / 2 / MR * MR);
    }
    const int64_t jm = (opg + mb - 1) / mb, jn = (N + nb - 1) / nb;
    const int chunk = kGemmF16Chunk, kcb = KB / chunk * chunk;
    const int64_t pfl = (int64_t)kcb * NBMAX / 2;  // floats per thread: a kcb x NBMAX fp16 block
    Tensor scr = scratch.alloc({nt * pfl});        // before the region: the arena is not thread-safe
    const float16_t* apk = reinterpret_cast<const float16_t*>(w.panels.data());
    parallel_for_dynamic(outer * jm * jn, [&](int64_t job) {
        const int64_t ng = job / (jm * jn), rest = job % (jm * jn), mi = rest / jn, cj = rest % jn;
        const int n = (int)(ng / g.groups), gr = (int)(ng % g.groups);
        const int64_t m0 = mi * mb, m1 = std::min<int64_t>(opg, m0 + mb), n0 = cj * nb, n1 = std::min(N, n0 + nb);
        const float* xg = x + ((int64_t)n * g.cin + (int64_t)gr * cpg) * HW;
        const int64_t coff = ((int64_t)n * g.cout + (int64_t)gr * opg) * N;
        float* yg = y + coff;
        const float* rg = residual ? residual + coff : nullptr;
        const float* bg = bias ? bias + (int64_t)gr * opg : nullptr;
        float16_t* bp = reinterpret_cast<float16_t*>(scr.data() + thread_index() * pfl);
        for (int64_t k0 = 0; k0 < K; k0 += kcb) {
            const int kc = (int)std::min<int64_t>(K - k0, kcb);
            const bool first = k0 == 0, last = k0 + kcb >= K;
            pack_b(s, xg, n0, (int)(n1 - n0), k0, kc, bp);
            for (int64_t m = m0; m < m1; m += MR) {
                const int mr = (int)std::min<int64_t>(MR, m1 - m);
                const float16_t* a = apk + ((gr * npan + m / MR) * K + k0) * MR;
                for (int64_t c = n0; c < n1; c += NR) {
                    const int nv = (int)std::min<int64_t>(NR, n1 - c);
                    alignas(16) float t[MR][NR] = {};
                    float32x4_t lo[MR], hi[MR];
                    if (!first)
                        for (int i = 0; i < mr; ++i) std::memcpy(t[i], yg + (m + i) * N + c, sizeof(float) * nv);
                    for (int i = 0; i < MR; ++i) lo[i] = vld1q_f32(t[i]), hi[i] = vld1q_f32(t[i] + 4);
                    gkh::tile(kc, chunk, a, bp + (c - n0) / NR * kc * NR, lo, hi);
                    for (int i = 0; i < MR; ++i) vst1q_f32(t[i], lo[i]), vst1q_f32(t[i] + 4, hi[i]);
                    for (int i = 0; i < mr; ++i) {
                        float* yr = yg + (m + i) * N + c;
                        for (int j = 0; j < nv; ++j) {
                            float v = t[i][j];
                            if (last) {
                                if (bg) v += bg[m + i];
                                if (rg) v += rg[(m + i) * N + c + j];
                                v = apply_act(v, act);
                            }
                            yr[j] = v;
                        }
                    }
                }
            }
        }
    });
}

void conv2d_nchw_f16_plain(const Conv2dShape& s, const float* x, const float* w, const float* bias,
                           const float* residual, Act act, float* y, int chunk) {
    P3D_CHECK(chunk >= 1, "conv2d_nchw_f16_plain: chunk ", chunk);
    const Conv2dGeom& g = s.g;
    const int opg = g.cout / g.groups, cpg = g.cin / g.groups, OH = s.oh(), OW = s.ow(), khw = g.kh * g.kw;
    const int64_t K = (int64_t)cpg * khw, HW = (int64_t)s.h * s.w;
    for (int n = 0; n < s.n; ++n)
        for (int co = 0; co < g.cout; ++co) {
            const float* xg = x + ((int64_t)n * g.cin + (int64_t)(co / opg) * cpg) * HW;
            for (int oh = 0; oh < OH; ++oh)
                for (int ow = 0; ow < OW; ++ow) {
                    float acc = 0.f;
                    for (int64_t k0 = 0; k0 < K; k0 += chunk) {
                        float16_t h = (float16_t)0.f;
                        for (int64_t k = k0; k < std::min(K, k0 + chunk); ++k) {
                            const int ci = (int)(k / khw), r = (int)(k % khw);
                            const int ih = oh * g.sh - g.ph + (r / g.kw) * g.dh, iw = ow * g.sw - g.pw + (r % g.kw) * g.dw;
                            const float16_t xv = ih >= 0 && ih < s.h && iw >= 0 && iw < s.w
                                                     ? (float16_t)xg[ci * HW + (int64_t)ih * s.w + iw]
                                                     : (float16_t)0.f;
                            const uint16_t wb = gkh::weight_bits(w[(int64_t)co * K + k]);
                            float16_t wv;
                            std::memcpy(&wv, &wb, sizeof wv);
                            h = vfmah_f16(h, xv, wv);  // h + x*w, one rounding
                        }
                        acc += (float)h;
                    }
                    const int64_t o = (((int64_t)n * g.cout + co) * OH + oh) * OW + ow;
                    float v = acc;
                    if (bias) v += bias[co];
                    if (residual) v += residual[o];
                    y[o] = apply_act(v, act);
                }
        }
}

}  // namespace p3d
#endif
