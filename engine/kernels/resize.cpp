#include "engine/kernels/resize.h"

#include <algorithm>
#include <cmath>

#include "engine/parallel.h"

namespace p3d {

float resize_scale(int64_t in, int64_t out, bool align_corners, double scale_factor) {
    if (align_corners) return out > 1 ? (float)(in - 1) / (float)(out - 1) : 0.f;
    return scale_factor > 0 ? (float)(1.0 / scale_factor) : (float)in / (float)out;
}

static inline int nearest_src(int dst, int in, int out, float r) {
    if (out == in) return dst;
    if (out == 2 * in) return dst >> 1;
    return (int)std::min<int64_t>((int64_t)std::floor((float)dst * r), in - 1);
}

struct Lin {
    int i0, i1;
    float l0, l1;
};
static inline Lin linear_src(int dst, int in, int out, float r, bool align_corners) {
    if (out == in) return {dst, dst, 1.f, 0.f};
    float src = align_corners ? r * (float)dst : r * ((float)dst + 0.5f) - 0.5f;
    if (!align_corners && src < 0.f) src = 0.f;
    int i0 = (int)src;
    int i1 = i0 + (i0 < in - 1 ? 1 : 0);
    float l1 = std::min(std::max(src - (float)i0, 0.f), 1.f);
    return {i0, i1, 1.f - l1, l1};
}

void upsample_nearest_nchw_f32(int64_t planes, int h, int w, int oh, int ow, float rh, float rw, const float* x, float* y) {
    parallel_for(planes * oh, [&](int64_t t) {
        const int64_t p = t / oh;
        const int a = (int)(t % oh);
        const float* xr = x + (p * h + nearest_src(a, h, oh, rh)) * w;
        float* yr = y + (p * oh + a) * ow;
        if (ow == w) {
            std::copy(xr, xr + w, yr);
        } else if (ow == 2 * w) {
            for (int b = 0; b < w; ++b) yr[2 * b] = yr[2 * b + 1] = xr[b];
        } else {
            for (int b = 0; b < ow; ++b) yr[b] = xr[nearest_src(b, w, ow, rw)];
        }
    });
}

void upsample_bilinear_nchw_f32(int64_t planes, int h, int w, int oh, int ow, float rh, float rw, bool ac,
                                const float* x, float* y) {
    // Tasks are blocks of kRows output rows of one plane; the column indices and weights are
    // computed once per block and column chunk (stack tables: no allocation) and reused by its rows.
    constexpr int kRows = 16, kCols = 256;
    const int64_t row_blocks = (oh + kRows - 1) / kRows;
    parallel_for(planes * row_blocks, [&](int64_t t) {
        const int64_t p = t / row_blocks;
        const int a0 = (int)(t % row_blocks) * kRows, a1 = std::min(a0 + kRows, oh);
        int c0[kCols], c1[kCols];
        float w0[kCols], w1[kCols];
        for (int b0 = 0; b0 < ow; b0 += kCols) {
            const int nb = std::min(kCols, ow - b0);
            for (int b = 0; b < nb; ++b) {
                const Lin lw = linear_src(b0 + b, w, ow, rw, ac);
                c0[b] = lw.i0, c1[b] = lw.i1, w0[b] = lw.l0, w1[b] = lw.l1;
            }
            for (int a = a0; a < a1; ++a) {
                const Lin lh = linear_src(a, h, oh, rh, ac);
                const float* x0 = x + (p * h + lh.i0) * w;
                const float* x1 = x + (p * h + lh.i1) * w;
                float* yr = y + (p * oh + a) * ow + b0;
                for (int b = 0; b < nb; ++b) {
                    const float t0 = x0[c0[b]] * w0[b] + x0[c1[b]] * w1[b];
                    const float t1 = x1[c0[b]] * w0[b] + x1[c1[b]] * w1[b];
                    yr[b] = t0 * lh.l0 + t1 * lh.l1;
                }
            }
        }
    });
}

void upsample_nearest_nchw_f32_ref(int64_t planes, int h, int w, int oh, int ow, float rh, float rw, const float* x, float* y) {
    for (int64_t p = 0; p < planes; ++p)
        for (int a = 0; a < oh; ++a)
            for (int b = 0; b < ow; ++b) {
                int sa = nearest_src(a, h, oh, rh), sb = nearest_src(b, w, ow, rw);
                y[(p * oh + a) * ow + b] = x[(p * h + sa) * w + sb];
            }
}

void upsample_bilinear_nchw_f32_ref(int64_t planes, int h, int w, int oh, int ow, float rh, float rw, bool ac,
                                    const float* x, float* y) {
    for (int64_t p = 0; p < planes; ++p)
        for (int a = 0; a < oh; ++a)
            for (int b = 0; b < ow; ++b) {
                Lin lh = linear_src(a, h, oh, rh, ac), lw = linear_src(b, w, ow, rw, ac);
                const float* xp = x + p * h * w;
                float t0 = xp[lh.i0 * w + lw.i0] * lw.l0 + xp[lh.i0 * w + lw.i1] * lw.l1;
                float t1 = xp[lh.i1 * w + lw.i0] * lw.l0 + xp[lh.i1 * w + lw.i1] * lw.l1;
                y[(p * oh + a) * ow + b] = t0 * lh.l0 + t1 * lh.l1;
            }
}

}  // namespace p3d
