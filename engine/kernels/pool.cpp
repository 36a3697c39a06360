#include "engine/kernels/pool.h"

#include <cmath>
#include <limits>

#include "engine/parallel.h"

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
        for (int ow = ow_lo; ow < ow_hi; ++ow) yr[ow] = ninf;
        for (int i = i0; i < i1; ++i) {
            const float* xr = x + (int64_t)(oh * s.sh - s.ph + i * s.dh) * s.w;
            for (int j = 0; j < s.kw; ++j) {
                const int64_t off = (int64_t)j * s.dw - s.pw;  // ow*sw + off >= 0 for interior columns
                const int sw = s.sw;
                for (int ow = ow_lo; ow < ow_hi; ++ow) {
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
