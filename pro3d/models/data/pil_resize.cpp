#include "pro3d/models/data/pil_resize.h"

#include <cmath>

#include "engine/check.h"
#include "engine/parallel.h"

namespace p3d {

namespace {

constexpr int kPrecisionBits = 32 - 8 - 2;  // Pillow's PRECISION_BITS

double bilinear(double x) {  // Pillow's bilinear_filter, support 1
    if (x < 0.0) x = -x;
    if (x < 1.0) return 1.0 - x;
    return 0.0;
}

double bicubic(double x) {  // Pillow's bicubic_filter, a = -0.5, support 2
    const double a = -0.5;
    if (x < 0.0) x = -x;
    if (x < 1.0) return ((a + 2.0) * x - (a + 3.0)) * x * x + 1;
    if (x < 2.0) return (((x - 5) * x + 8) * x - 4) * a;
    return 0.0;
}

inline uint8_t clip8(int v) {
    v >>= kPrecisionBits;
    return (uint8_t)(v < 0 ? 0 : v > 255 ? 255 : v);
}

// One output pixel of either pass (Pillow's ImagingResampleHorizontal/Vertical_8bpc inner loop):
// n taps k at p, p + step, ...; 3 channels; rounding offset, >> PRECISION_BITS, clip.
inline void resample3(const uint8_t* p, ptrdiff_t step, const int32_t* k, int n, uint8_t* out) {
    int s0 = 1 << (kPrecisionBits - 1), s1 = s0, s2 = s0;
    for (int i = 0; i < n; ++i, p += step) {
        s0 += p[0] * k[i];
        s1 += p[1] * k[i];
        s2 += p[2] * k[i];
    }
    out[0] = clip8(s0);
    out[1] = clip8(s1);
    out[2] = clip8(s2);
}

}  // namespace

PilResizer::Axis PilResizer::coeffs(int in_size, int out_size, PilFilter filter) {
    // precompute_coeffs + normalize_coeffs_8bpc (box = (0, in_size) as float)
    Axis a;
    const double scale = (double)((float)in_size - 0.f) / out_size;
    const double filterscale = scale < 1.0 ? 1.0 : scale;
    double (*fn)(double) = filter == PilFilter::Bilinear ? bilinear : bicubic;
    const double support = (filter == PilFilter::Bilinear ? 1.0 : 2.0) * filterscale;
    a.ksize = (int)std::ceil(support) * 2 + 1;
    a.bounds.resize(2 * (size_t)out_size);
    a.k.assign((size_t)out_size * a.ksize, 0);
    std::vector<double> w(a.ksize);
    for (int xx = 0; xx < out_size; ++xx) {
        const double center = 0.0 + (xx + 0.5) * scale;
        const double ss = 1.0 / filterscale;
        int xmin = (int)(center - support + 0.5);
        if (xmin < 0) xmin = 0;
        int xmax = (int)(center + support + 0.5);
        if (xmax > in_size) xmax = in_size;
        xmax -= xmin;
        double ww = 0.0;
        for (int x = 0; x < xmax; ++x) {
            w[x] = fn((x + xmin - center + 0.5) * ss);
            ww += w[x];
        }
        for (int x = 0; x < xmax; ++x) {
            const double v = ww != 0.0 ? w[x] / ww : w[x];
            a.k[(size_t)xx * a.ksize + x] = v < 0 ? (int32_t)(-0.5 + v * (1 << kPrecisionBits))
                                                  : (int32_t)(0.5 + v * (1 << kPrecisionBits));
        }
        a.bounds[2 * xx] = xmin;
        a.bounds[2 * xx + 1] = xmax;
    }
    return a;
}

PilResizer::PilResizer(int in_w, int in_h, int out_w, int out_h, PilFilter filter)
    : in_w_(in_w), in_h_(in_h), out_w_(out_w), out_h_(out_h) {
    P3D_CHECK(in_w > 0 && in_h > 0 && out_w > 0 && out_h > 0, "PilResizer: sizes must be positive");
    hx_ = coeffs(in_w, out_w, filter);
    vy_ = coeffs(in_h, out_h, filter);
    y_first_ = vy_.bounds[0];
    y_last_ = vy_.bounds[2 * (out_h - 1)] + vy_.bounds[2 * (out_h - 1) + 1];
}

void PilResizer::run(const cv::Mat& src, cv::Mat& dst) {
    P3D_CHECK(src.type() == CV_8UC3 && src.cols == in_w_ && src.rows == in_h_, "PilResizer: expected an 8-bit ",
              in_w_, "x", in_h_, " 3-channel image, got ", src.cols, "x", src.rows);
    // Pillow skips a pass whose size does not change (need_horizontal / need_vertical).
    const bool need_h = out_w_ != in_w_, need_v = out_h_ != in_h_;
    const cv::Mat* v_in = &src;
    int v_off = 0;  // row of v_in holding source row y_first_ (the vertical bounds are shifted)
    if (need_h) {
        const int rows = y_last_ - y_first_;
        tmp_.create(rows, out_w_, CV_8UC3);
        parallel_for(rows, [&](int64_t r) {
            const uint8_t* in = src.ptr<uint8_t>((int)r + y_first_);
            uint8_t* out = tmp_.ptr<uint8_t>((int)r);
            for (int xx = 0; xx < out_w_; ++xx) {
                const int xmin = hx_.bounds[2 * xx], xmax = hx_.bounds[2 * xx + 1];
                resample3(in + xmin * 3, 3, hx_.k.data() + (size_t)xx * hx_.ksize, xmax, out + xx * 3);
            }
        });
        v_in = &tmp_;
        v_off = y_first_;
    }
    if (!need_v) {
        if (need_h) tmp_.copyTo(dst);
        else src.copyTo(dst);
        return;
    }
    dst.create(out_h_, out_w_, CV_8UC3);
    const int W = v_in->cols;
    // Row by row: acc[x] = round + sum_i k[i] * in[ymin + i][x] over a chunk of the row (contiguous,
    // so it vectorises); integer sums, so the order of the taps does not change the result.
    parallel_for(out_h_, [&](int64_t yy) {
        const int ymin = vy_.bounds[2 * yy] - v_off, ymax = vy_.bounds[2 * yy + 1];
        const int32_t* k = vy_.k.data() + (size_t)yy * vy_.ksize;
        uint8_t* out = dst.ptr<uint8_t>((int)yy);
        const uint8_t* in = v_in->ptr<uint8_t>(ymin);
        const ptrdiff_t step = (ptrdiff_t)v_in->step[0];
        constexpr int kChunk = 1024;
        int32_t acc[kChunk];
        const int n = W * 3;
        for (int x0 = 0; x0 < n; x0 += kChunk) {
            const int m = n - x0 < kChunk ? n - x0 : kChunk;
            for (int x = 0; x < m; ++x) acc[x] = 1 << (kPrecisionBits - 1);
            for (int i = 0; i < ymax; ++i) {
                const uint8_t* r = in + i * step + x0;
                const int32_t ki = k[i];
                for (int x = 0; x < m; ++x) acc[x] += (int32_t)r[x] * ki;
            }
            for (int x = 0; x < m; ++x) out[x0 + x] = clip8(acc[x]);
        }
    });
}

cv::Mat pil_resize(const cv::Mat& src, int out_w, int out_h, PilFilter filter) {
    PilResizer r(src.cols, src.rows, out_w, out_h, filter);
    cv::Mat dst;
    r.run(src, dst);
    return dst;
}

}  // namespace p3d
