#include "engine/kernels/pool.h"

#include <cmath>
#include <limits>

#include "engine/parallel.h"
#include "engine/simd.h"

namespace p3d {

// PyTorch's max-pool update: a NaN always replaces the running max (and then stays).
static inline float max_update(float m, float v) { return (v > m || std::isnan(v)) ? v : m; }

static void maxpool_plane_ref(const Pool2dShape& s, const float* x, float* y) {
    const int OH = s.oh(), OW = s.ow();
    for (int oh = 0; oh < OH; ++oh)
        for (int ow = 0; ow < OW; ++ow) {
            float m = -std::numeric_limits<float>::infinity();
            for (int i = 0; i < s.kh; ++i) {
                int ih = oh * s.sh - s.ph + i * s.dh;
                if (ih < 0 || ih >= s.h) continue;
                for (int j = 0; j < s.kw; ++j) {
                    int iw = ow * s.sw - s.pw + j * s.dw;
                    if (iw < 0 || iw >= s.w) continue;
                    m = max_update(m, x[(int64_t)ih * s.w + iw]);
                }
            }
            y[(int64_t)oh * OW + ow] = m;
        }
}

void maxpool2d_nchw_f32_ref(const Pool2dShape& s, const float* x, float* y) {
    const int64_t planes = (int64_t)s.n * s.c, in_sz = (int64_t)s.h * s.w, out_sz = (int64_t)s.oh() * s.ow();
    for (int64_t p = 0; p < planes; ++p) maxpool_plane_ref(s, x + p * in_sz, y + p * out_sz);
}

// One plane. Windows are visited in the same (i, j) order as the naive twin, so results are
// bit-identical (max is exact; the order only matters for which NaN payload survives).
static void maxpool_plane(const Pool2dShape& s, const float* x, float* y) {
    const int OH = s.oh(), OW = s.ow();
    // Output columns [ow_lo, ow_hi) have every tap inside the row.
    int ow_lo = 0, ow_hi = 0;
    while (ow_lo < OW && ow_lo * s.sw - s.pw < 0) ++ow_lo;
    ow_hi = ow_lo;
    while (ow_hi < OW && ow_hi * s.sw - s.pw + (s.kw - 1) * s.dw < s.w) ++ow_hi;
    const float ninf = -std::numeric_limits<float>::infinity();
    for (int oh = 0; oh < OH; ++oh) {
        int i0 = 0, i1 = s.kh;  // valid kernel rows
        while (i0 < s.kh && oh * s.sh - s.ph + i0 * s.dh < 0) ++i0;
        while (i1 > i0 && oh * s.sh - s.ph + (i1 - 1) * s.dh >= s.h) --i1;
        float* yr = y + (int64_t)oh * OW;
        auto border = [&](int ow) {
            float m = ninf;
            for (int i = i0; i < i1; ++i) {
                const float* xr = x + (int64_t)(oh * s.sh - s.ph + i * s.dh) * s.w;
                for (int j = 0; j < s.kw; ++j) {
                    int iw = ow * s.sw - s.pw + j * s.dw;
                    if (iw >= 0 && iw < s.w) m = max_update(m, xr[iw]);
                }
            }
            yr[ow] = m;
        };
        for (int ow = 0; ow < ow_lo && ow < OW; ++ow) border(ow);
        // Interior: the output row itself accumulates, tap by tap, so the inner loop runs over
        // output columns (vectorisable, also for stride 2) in the same (i, j) order per output.
        int ow_v = ow_lo;  // columns [ow_lo, ow_v) done by the vector path below
#ifdef P3D_HAVE_VEC512
        if (s.kw == 3 && s.sw == 2 && s.dw == 1) {
            // ResNet's 3x3/2 pool: 16 outputs at a time; taps j = 0, 1, 2 are the even, odd and
            // shifted-even lanes of the row, visited in the same (i, j) order with the same
            // update rule as the scalar loop (so also NaN-exact). Loads stay inside the taps.
            const __m512i ev = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
            const __m512i od = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
            for (; ow_v + 16 <= ow_hi; ow_v += 16) {
                __m512 m = _mm512_set1_ps(ninf);
                for (int i = i0; i < i1; ++i) {
                    const float* b = x + (int64_t)(oh * s.sh - s.ph + i * s.dh) * s.w + (int64_t)ow_v * 2 - s.pw;
                    const __m512 a0 = _mm512_loadu_ps(b), a1 = _mm512_loadu_ps(b + 16);
                    const __m512 c0 = _mm512_loadu_ps(b + 2), c1 = _mm512_maskz_loadu_ps(0x7fff, b + 18);
                    const __m512 tap[3] = {_mm512_permutex2var_ps(a0, ev, a1), _mm512_permutex2var_ps(a0, od, a1),
                                           _mm512_permutex2var_ps(c0, ev, c1)};
                    for (int j = 0; j < 3; ++j) {
                        const __mmask16 take = _mm512_cmp_ps_mask(tap[j], m, _CMP_GT_OQ) |
                                               _mm512_cmp_ps_mask(tap[j], tap[j], _CMP_UNORD_Q);
                        m = _mm512_mask_blend_ps(take, m, tap[j]);
                    }
                }
                _mm512_storeu_ps(yr + ow_v, m);
            }
        }
#endif
#ifdef P3D_HAVE_VECNEON
        if (s.kw == 3 && s.sw == 2 && s.dw == 1) {
            // The same 3x3/2 interior, 4 outputs at a time: taps j = 0, 1 are the even and odd
            // lanes of a de-interleaving load (LD2) of b[0..7], tap 2 the even lanes shifted by
            // one with b[8] (loads stay inside the taps); same (i, j) order and update rule.
            for (; ow_v + 4 <= ow_hi; ow_v += 4) {
                float32x4_t m = vdupq_n_f32(ninf);
                for (int i = i0; i < i1; ++i) {
                    const float* b = x + (int64_t)(oh * s.sh - s.ph + i * s.dh) * s.w + (int64_t)ow_v * 2 - s.pw;
                    const float32x4x2_t eo = vld2q_f32(b);
                    const float32x4_t tap[3] = {eo.val[0], eo.val[1], vextq_f32(eo.val[0], vdupq_n_f32(b[8]), 1)};
                    for (int j = 0; j < 3; ++j) {  // take = tap > m || tap is NaN
                        const uint32x4_t take = vorrq_u32(vcgtq_f32(tap[j], m), vmvnq_u32(vceqq_f32(tap[j], tap[j])));
                        m = vbslq_f32(take, tap[j], m);
                    }
                }
                vst1q_f32(yr + ow_v, m);
            }
        }
#endif
        for (int ow = ow_v; ow < ow_hi; ++ow) yr[ow] = ninf;
        for (int i = i0; i < i1; ++i) {
            const float* xr = x + (int64_t)(oh * s.sh - s.ph + i * s.dh) * s.w;
            for (int j = 0; j < s.kw; ++j) {
                const int64_t off = (int64_t)j * s.dw - s.pw;  // ow*sw + off >= 0 for interior columns
                const int sw = s.sw;
                for (int ow = ow_v; ow < ow_hi; ++ow) {
                    const float v = xr[(int64_t)ow * sw + off], m = yr[ow];
                    yr[ow] = (v > m || v != v) ? v : m;
                }
            }
        }
        for (int ow = ow_hi > ow_lo ? ow_hi : ow_lo; ow < OW; ++ow) border(ow);
    }
}

void maxpool2d_nchw_f32(const Pool2dShape& s, const float* x, float* y) {
    const int64_t planes = (int64_t)s.n * s.c, in_sz = (int64_t)s.h * s.w, out_sz = (int64_t)s.oh() * s.ow();
    parallel_for(planes, [&](int64_t p) { maxpool_plane(s, x + p * in_sz, y + p * out_sz); });
}

static inline int adaptive_start(int o, int in, int out) { return (int)(((int64_t)o * in) / out); }
static inline int adaptive_end(int o, int in, int out) { return (int)(((int64_t)(o + 1) * in + out - 1) / out); }

static void adaptive_plane(int h, int w, int oh, int ow, const float* x, float* y) {
    for (int a = 0; a < oh; ++a) {
        int h0 = adaptive_start(a, h, oh), h1 = adaptive_end(a, h, oh);
        for (int b = 0; b < ow; ++b) {
            int w0 = adaptive_start(b, w, ow), w1 = adaptive_end(b, w, ow);
            double sum = 0;
            for (int i = h0; i < h1; ++i)
                for (int j = w0; j < w1; ++j) sum += x[(int64_t)i * w + j];
            y[(int64_t)a * ow + b] = (float)(sum / ((double)(h1 - h0) * (w1 - w0)));
        }
    }
}

void adaptive_avgpool2d_nchw_f32(int64_t planes, int h, int w, int oh, int ow, const float* x, float* y) {
    const int64_t in_sz = (int64_t)h * w, out_sz = (int64_t)oh * ow;
    parallel_for(planes, [&](int64_t p) { adaptive_plane(h, w, oh, ow, x + p * in_sz, y + p * out_sz); });
}

void adaptive_avgpool2d_nchw_f32_ref(int64_t planes, int h, int w, int oh, int ow, const float* x, float* y) {
    for (int64_t p = 0; p < planes; ++p)
        for (int a = 0; a < oh; ++a)
            for (int b = 0; b < ow; ++b) {
                int h0 = (int)std::floor((double)a * h / oh), h1 = (int)std::ceil((double)(a + 1) * h / oh);
                int w0 = (int)std::floor((double)b * w / ow), w1 = (int)std::ceil((double)(b + 1) * w / ow);
                double sum = 0;
                for (int i = h0; i < h1; ++i)
                    for (int j = w0; j < w1; ++j) sum += x[p * h * w + (int64_t)i * w + j];
                y[p * oh * ow + (int64_t)a * ow + b] = (float)(sum / ((double)(h1 - h0) * (w1 - w0)));
            }
}

}  // namespace p3d
