// LayerNorm / GroupNorm kernels. Two-pass statistics (mean, then the sum of squared deviations),
// which is as accurate as PyTorch's Welford for the row sizes used here and vectorises simply.
// Vector partial sums are combined in a fixed order, so each row's result is deterministic.
#include "engine/kernels/norm.h"

#include <cmath>

#include "engine/parallel.h"
#include "engine/simd.h"

namespace p3d {

using simd::Vec;
static constexpr int W = Vec::W;

namespace {

// sum of z = x (+ r) over n floats; also writes z to out when out != null (the residual sum).
inline double sum_f32(int64_t n, const float* x, const float* r, float* out) {
    Vec a0 = Vec::zero(), a1 = Vec::zero();
    int64_t i = 0;
    for (; i + 2 * W <= n; i += 2 * W) {
        Vec z0 = Vec::load(x + i), z1 = Vec::load(x + i + W);
        if (r) {
            z0 = z0 + Vec::load(r + i);
            z1 = z1 + Vec::load(r + i + W);
        }
        if (out) {
            z0.store(out + i);
            z1.store(out + i + W);
        }
        a0 = a0 + z0;
        a1 = a1 + z1;
    }
    for (; i < n; i += W) {
        int m = (int)(n - i < W ? n - i : W);
        Vec z = Vec::load_n(x + i, m);
        if (r) z = z + Vec::load_n(r + i, m);
        if (out) z.store_n(out + i, m);
        a0 = a0 + z;
    }
    return (double)(a0 + a1).hsum();
}

// sum of (x - mean)^2 over n floats.
inline double sqdev_f32(int64_t n, const float* x, float mean) {
    const Vec mv = Vec::set1(mean);
    Vec a0 = Vec::zero(), a1 = Vec::zero();
    int64_t i = 0;
    for (; i + 2 * W <= n; i += 2 * W) {
        Vec d0 = Vec::load(x + i) - mv, d1 = Vec::load(x + i + W) - mv;
        a0 = fma(d0, d0, a0);
        a1 = fma(d1, d1, a1);
    }
    for (; i + W <= n; i += W) {
        Vec d0 = Vec::load(x + i) - mv;
        a0 = fma(d0, d0, a0);
    }
    if (i < n) {
        // Tail: load_n zero-fills the unused lanes of both operands, so their deviation is 0.
        float mb[W];
        for (int k = 0; k < W; ++k) mb[k] = mean;
        int m = (int)(n - i);
        Vec d = Vec::load_n(x + i, m) - Vec::load_n(mb, m);
        a0 = fma(d, d, a0);
    }
    return (double)(a0 + a1).hsum();
}

// y = (x - mean) * rstd * g + b over n floats (g, b per element, optional).
inline void affine_f32(int64_t n, const float* x, float mean, float rstd, const float* g, const float* b, float* y) {
    const Vec mv = Vec::set1(mean), sv = Vec::set1(rstd);
    int64_t i = 0;
    for (; i < n; i += W) {
        int m = (int)(n - i < W ? n - i : W);
        Vec v = (Vec::load_n(x + i, m) - mv) * sv;
        if (g) v = v * Vec::load_n(g + i, m);
        if (b) v = v + Vec::load_n(b + i, m);
        v.store_n(y + i, m);
    }
}

}  // namespace

void layernorm_rows_f32(int64_t rows, int64_t d, const float* x, const float* res, const float* gamma,
                        const float* beta, float eps, float* y) {
    parallel_for_range(rows, 8, [&](int64_t r0, int64_t r1) {
        for (int64_t r = r0; r < r1; ++r) {
            const float* xr = x + r * d;
            float* yr = y + r * d;
            // With a residual, z = x + res is materialised in y first (y may alias x or res).
            const float* z = xr;
            double s;
            if (res) {
                s = sum_f32(d, xr, res + r * d, yr);
                z = yr;
            } else {
                s = sum_f32(d, xr, nullptr, nullptr);
            }
            const float mean = (float)(s / (double)d);
            const double var = sqdev_f32(d, z, mean) / (double)d;
            const float rstd = (float)(1.0 / std::sqrt(var + (double)eps));
            affine_f32(d, z, mean, rstd, gamma, beta, yr);
        }
    });
}

void layernorm_rows_f32_ref(int64_t rows, int64_t d, const float* x, const float* res, const float* gamma,
                            const float* beta, float eps, float* y) {
    for (int64_t r = 0; r < rows; ++r) {
        double s = 0, ss = 0;
        for (int64_t i = 0; i < d; ++i) s += (double)x[r * d + i] + (res ? (double)res[r * d + i] : 0.0);
        const double mean = s / (double)d;
        for (int64_t i = 0; i < d; ++i) {
            double z = (double)x[r * d + i] + (res ? (double)res[r * d + i] : 0.0);
            ss += (z - mean) * (z - mean);
        }
        const double rstd = 1.0 / std::sqrt(ss / (double)d + (double)eps);
        for (int64_t i = 0; i < d; ++i) {
            double z = (double)x[r * d + i] + (res ? (double)res[r * d + i] : 0.0);
            double v = (z - mean) * rstd * (gamma ? (double)gamma[i] : 1.0) + (beta ? (double)beta[i] : 0.0);
            y[r * d + i] = (float)v;
        }
    }
}

void groupnorm_nchw_f32(int64_t n, int64_t c, int64_t hw, int64_t groups, const float* x, const float* gamma,
                        const float* beta, float eps, float* y) {
    const int64_t cpg = c / groups, gsz = cpg * hw;
    // One (image, group) per work item: its statistics and its normalisation.
    parallel_for(n * groups, [&](int64_t ng) {
        const int64_t img = ng / groups, g = ng % groups;
        const float* xg = x + (img * c + g * cpg) * hw;
        float* yg = y + (img * c + g * cpg) * hw;
        // Per-channel partial sums combined in double: 8 x 20736 floats must not lose precision.
        double s = 0;
        for (int64_t ch = 0; ch < cpg; ++ch) s += sum_f32(hw, xg + ch * hw, nullptr, nullptr);
        const float mean = (float)(s / (double)gsz);
        double ss = 0;
        for (int64_t ch = 0; ch < cpg; ++ch) ss += sqdev_f32(hw, xg + ch * hw, mean);
        const float rstd = (float)(1.0 / std::sqrt(ss / (double)gsz + (double)eps));
        for (int64_t ch = 0; ch < cpg; ++ch) {
            const int64_t cc = g * cpg + ch;
            // Per channel the affine is y = x * a + b with a = rstd * gamma, b = beta - mean * a.
            const float a = rstd * (gamma ? gamma[cc] : 1.f);
            const float bb = (beta ? beta[cc] : 0.f) - mean * a;
            const Vec av = Vec::set1(a), bv = Vec::set1(bb);
            const float* xc = xg + ch * hw;
            float* yc = yg + ch * hw;
            for (int64_t i = 0; i < hw; i += W) {
                int m = (int)(hw - i < W ? hw - i : W);
                fma(Vec::load_n(xc + i, m), av, bv).store_n(yc + i, m);
            }
        }
    });
}

void groupnorm_nchw_f32_ref(int64_t n, int64_t c, int64_t hw, int64_t groups, const float* x,
                            const float* gamma, const float* beta, float eps, float* y) {
    const int64_t cpg = c / groups, gsz = cpg * hw;
    for (int64_t img = 0; img < n; ++img)
        for (int64_t g = 0; g < groups; ++g) {
            const float* xg = x + (img * c + g * cpg) * hw;
            float* yg = y + (img * c + g * cpg) * hw;
            double s = 0, ss = 0;
            for (int64_t i = 0; i < gsz; ++i) s += xg[i];
            const double mean = s / (double)gsz;
            for (int64_t i = 0; i < gsz; ++i) ss += ((double)xg[i] - mean) * ((double)xg[i] - mean);
            const double rstd = 1.0 / std::sqrt(ss / (double)gsz + (double)eps);
            for (int64_t i = 0; i < gsz; ++i) {
                const int64_t cc = g * cpg + i / hw;
                yg[i] = (float)(((double)xg[i] - mean) * rstd * (gamma ? (double)gamma[cc] : 1.0) +
                                (beta ? (double)beta[cc] : 0.0));
            }
        }
}

}  // namespace p3d
