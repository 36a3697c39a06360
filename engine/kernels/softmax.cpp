// Softmax over rows, with a vectorised exp (Cephes-style expf: range reduction by ln 2 in two
// parts, degree-5 polynomial, scale by 2^n). Max error ~2 ulp against std::exp; inputs below
// -87.3 (including -inf from masks) give exactly 0, so masked keys get probability 0; inputs above 88 saturate at exp(88).
// The AVX-512, AVX2 and NEON exp_v give the same bits lane for lane (same operations; NaN gives
// exp(88) on all three); the row sums differ between them by lane count (16, 8, 4 partials).
#include "engine/kernels/softmax.h"

#include <cmath>
#include <limits>

#include "engine/parallel.h"
#include "engine/simd.h"

namespace p3d {

namespace {

constexpr float kExpHi = 88.0f, kExpLo = -87.3365447505531f;

inline float exp_scalar(float x) {
    if (x < kExpLo) return 0.f;
    return std::exp(x);
}

#if defined(__AVX512F__)
constexpr int kW = 16;
inline __m512 exp_v(__m512 x) {
    const __m512 hi = _mm512_set1_ps(kExpHi), lo = _mm512_set1_ps(kExpLo);
    __mmask16 under = _mm512_cmp_ps_mask(x, lo, _CMP_LT_OQ);  // false for NaN; min/max then give exp(88)
    x = _mm512_min_ps(x, hi);
    x = _mm512_max_ps(x, lo);
    __m512 n = _mm512_roundscale_ps(_mm512_mul_ps(x, _mm512_set1_ps(1.44269504088896341f)),
                                    _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    __m512 r = _mm512_fnmadd_ps(n, _mm512_set1_ps(0.693359375f), x);
    r = _mm512_fnmadd_ps(n, _mm512_set1_ps(-2.12194440e-4f), r);
    __m512 p = _mm512_set1_ps(1.9875691500e-4f);
    p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.3981999507e-3f));
    p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(8.3334519073e-3f));
    p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(4.1665795894e-2f));
    p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.6666665459e-1f));
    p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(5.0000001201e-1f));
    __m512 r2 = _mm512_mul_ps(r, r);
    p = _mm512_fmadd_ps(p, r2, _mm512_add_ps(r, _mm512_set1_ps(1.f)));
    // scalef computes p * 2^n exactly (also into the denormal range)
    __m512 y = _mm512_scalef_ps(p, n);
    return _mm512_mask_blend_ps(under, y, _mm512_setzero_ps());
}
inline __m512 loadn(const float* p, int n) { return _mm512_maskz_loadu_ps((__mmask16)((1u << n) - 1u), p); }
inline void storen(float* p, __m512 v, int n) { _mm512_mask_storeu_ps(p, (__mmask16)((1u << n) - 1u), v); }
#elif defined(__AVX2__) && defined(__FMA__)
constexpr int kW = 8;
inline __m256 exp_v(__m256 x) {
    const __m256 hi = _mm256_set1_ps(kExpHi), lo = _mm256_set1_ps(kExpLo);
    __m256 under = _mm256_cmp_ps(x, lo, _CMP_LT_OQ);
    x = _mm256_min_ps(x, hi);
    x = _mm256_max_ps(x, lo);
    __m256 n = _mm256_round_ps(_mm256_mul_ps(x, _mm256_set1_ps(1.44269504088896341f)),
                               _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    __m256 r = _mm256_fnmadd_ps(n, _mm256_set1_ps(0.693359375f), x);
    r = _mm256_fnmadd_ps(n, _mm256_set1_ps(-2.12194440e-4f), r);
    __m256 p = _mm256_set1_ps(1.9875691500e-4f);
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.3981999507e-3f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(8.3334519073e-3f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(4.1665795894e-2f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.6666665459e-1f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(5.0000001201e-1f));
    __m256 r2 = _mm256_mul_ps(r, r);
    p = _mm256_fmadd_ps(p, r2, _mm256_add_ps(r, _mm256_set1_ps(1.f)));
    // 2^n via the exponent bits; n >= -126 here because x >= kExpLo (n = -126 only for the clamp).
    __m256i e = _mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)), 23);
    __m256 y = _mm256_mul_ps(p, _mm256_castsi256_ps(e));
    return _mm256_andnot_ps(under, y);
}
inline __m256i maskn(int n) {
    alignas(32) static const int32_t m[16] = {-1, -1, -1, -1, -1, -1, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0};
    return _mm256_loadu_si256(reinterpret_cast<const __m256i*>(m + 8 - n));
}
inline __m256 loadn(const float* p, int n) { return _mm256_maskload_ps(p, maskn(n)); }
inline void storen(float* p, __m256 v, int n) { _mm256_maskstore_ps(p, maskn(n), v); }
#elif defined(__aarch64__) && defined(__ARM_NEON)
constexpr int kW = 4;
// The AVX2 exp_v, operation for operation (vfmsq/vfmaq where it has fnmadd/fmadd: the same single
// rounding), so every lane equals the AVX2 lane bit for bit; min/max take x86's NaN rule (the
// non-NaN second operand, as VecNeon's min/max), so NaN gives exp(88) there as on x86.
inline float32x4_t exp_v(float32x4_t x) {
    const float32x4_t hi = vdupq_n_f32(kExpHi), lo = vdupq_n_f32(kExpLo);
    const uint32x4_t under = vcltq_f32(x, lo);  // false for NaN
    x = vbslq_f32(vcltq_f32(x, hi), x, hi);
    x = vbslq_f32(vcgtq_f32(x, lo), x, lo);
    const float32x4_t n = vrndnq_f32(vmulq_f32(x, vdupq_n_f32(1.44269504088896341f)));  // ties to even
    float32x4_t r = vfmsq_f32(x, n, vdupq_n_f32(0.693359375f));
    r = vfmsq_f32(r, n, vdupq_n_f32(-2.12194440e-4f));
    float32x4_t p = vdupq_n_f32(1.9875691500e-4f);
    p = vfmaq_f32(vdupq_n_f32(1.3981999507e-3f), p, r);
    p = vfmaq_f32(vdupq_n_f32(8.3334519073e-3f), p, r);
    p = vfmaq_f32(vdupq_n_f32(4.1665795894e-2f), p, r);
    p = vfmaq_f32(vdupq_n_f32(1.6666665459e-1f), p, r);
    p = vfmaq_f32(vdupq_n_f32(5.0000001201e-1f), p, r);
    const float32x4_t r2 = vmulq_f32(r, r);
    p = vfmaq_f32(vaddq_f32(r, vdupq_n_f32(1.f)), p, r2);
    // 2^n via the exponent bits, n in [-126, 127] (n is integral: the conversion is exact)
    const int32x4_t e = vshlq_n_s32(vaddq_s32(vcvtq_s32_f32(n), vdupq_n_s32(127)), 23);
    const float32x4_t y = vmulq_f32(p, vreinterpretq_f32_s32(e));
    return vreinterpretq_f32_u32(vbicq_u32(vreinterpretq_u32_f32(y), under));
}
inline float32x4_t loadn(const float* p, int n) { return simd::VecNeon::load_n(p, n).v; }
inline void storen(float* p, float32x4_t v, int n) { simd::VecNeon{v}.store_n(p, n); }
inline uint32x4_t maskn(int n) {  // lanes < n all ones
    const uint32_t idx[4] = {0, 1, 2, 3};
    return vcltq_u32(vld1q_u32(idx), vdupq_n_u32((uint32_t)n));
}
#else
constexpr int kW = 1;
#endif

// y[0..n) = exp(x[0..n) - m); returns the sum (fixed order: lane partials, then hsum).
inline float exp_sub_sum(int64_t n, const float* x, float m, float* y) {
#if defined(__AVX512F__)
    const __m512 mv = _mm512_set1_ps(m);
    __m512 acc = _mm512_setzero_ps();
    int64_t i = 0;
    for (; i + kW <= n; i += kW) {
        __m512 e = exp_v(_mm512_sub_ps(_mm512_loadu_ps(x + i), mv));
        _mm512_storeu_ps(y + i, e);
        acc = _mm512_add_ps(acc, e);
    }
    if (i < n) {
        int r = (int)(n - i);
        __m512 e = exp_v(_mm512_sub_ps(loadn(x + i, r), mv));
        e = _mm512_maskz_mov_ps((__mmask16)((1u << r) - 1u), e);
        storen(y + i, e, r);
        acc = _mm512_add_ps(acc, e);
    }
    return _mm512_reduce_add_ps(acc);
#elif defined(__AVX2__) && defined(__FMA__)
    const __m256 mv = _mm256_set1_ps(m);
    __m256 acc = _mm256_setzero_ps();
    int64_t i = 0;
    for (; i + kW <= n; i += kW) {
        __m256 e = exp_v(_mm256_sub_ps(_mm256_loadu_ps(x + i), mv));
        _mm256_storeu_ps(y + i, e);
        acc = _mm256_add_ps(acc, e);
    }
    if (i < n) {
        int r = (int)(n - i);
        __m256 e = exp_v(_mm256_sub_ps(loadn(x + i, r), mv));
        e = _mm256_and_ps(e, _mm256_castsi256_ps(maskn(r)));
        storen(y + i, e, r);
        acc = _mm256_add_ps(acc, e);
    }
    simd::Vec256 a{acc};
    return a.hsum();
#elif defined(__aarch64__) && defined(__ARM_NEON)
    const float32x4_t mv = vdupq_n_f32(m);
    float32x4_t acc = vdupq_n_f32(0.f);
    int64_t i = 0;
    for (; i + kW <= n; i += kW) {
        const float32x4_t e = exp_v(vsubq_f32(vld1q_f32(x + i), mv));
        vst1q_f32(y + i, e);
        acc = vaddq_f32(acc, e);
    }
    if (i < n) {
        const int r = (int)(n - i);
        float32x4_t e = exp_v(vsubq_f32(loadn(x + i, r), mv));
        e = vreinterpretq_f32_u32(vandq_u32(vreinterpretq_u32_f32(e), maskn(r)));
        storen(y + i, e, r);
        acc = vaddq_f32(acc, e);
    }
    return simd::VecNeon{acc}.hsum();  // (a0 + a1) + (a2 + a3)
#else
    float s = 0.f;
    for (int64_t i = 0; i < n; ++i) {
        y[i] = exp_scalar(x[i] - m);
        s += y[i];
    }
    return s;
#endif
}

inline float row_max(int64_t n, const float* x) {
    using simd::Vec;
    const float ninf = -std::numeric_limits<float>::infinity();
    Vec mv = Vec::set1(ninf);
    int64_t i = 0;
    for (; i + Vec::W <= n; i += Vec::W) mv = max(mv, Vec::load(x + i));
    float tmp[Vec::W];
    mv.store(tmp);
    float m = ninf;
    for (int k = 0; k < Vec::W; ++k) m = tmp[k] > m ? tmp[k] : m;
    for (; i < n; ++i) m = x[i] > m ? x[i] : m;
    return m;
}

inline void scale_row(int64_t n, float* y, float s) {
    using simd::Vec;
    const Vec sv = Vec::set1(s);
    int64_t i = 0;
    for (; i + Vec::W <= n; i += Vec::W) (Vec::load(y + i) * sv).store(y + i);
    for (; i < n; ++i) y[i] *= s;
}

}  // namespace

void exp_f32(int64_t n, const float* x, float* y) {
#if defined(__AVX512F__)
    int64_t i = 0;
    for (; i + kW <= n; i += kW) _mm512_storeu_ps(y + i, exp_v(_mm512_loadu_ps(x + i)));
    if (i < n) storen(y + i, exp_v(loadn(x + i, (int)(n - i))), (int)(n - i));
#elif defined(__AVX2__) && defined(__FMA__)
    int64_t i = 0;
    for (; i + kW <= n; i += kW) _mm256_storeu_ps(y + i, exp_v(_mm256_loadu_ps(x + i)));
    if (i < n) storen(y + i, exp_v(loadn(x + i, (int)(n - i))), (int)(n - i));
#elif defined(__aarch64__) && defined(__ARM_NEON)
    int64_t i = 0;
    for (; i + kW <= n; i += kW) vst1q_f32(y + i, exp_v(vld1q_f32(x + i)));
    if (i < n) storen(y + i, exp_v(loadn(x + i, (int)(n - i))), (int)(n - i));
#else
    for (int64_t i = 0; i < n; ++i) y[i] = exp_scalar(x[i]);
#endif
}

void softmax_row_inplace_f32(int64_t n, float* v) {
    const float m = row_max(n, v);
    if (m == -std::numeric_limits<float>::infinity()) {  // every entry masked
        for (int64_t i = 0; i < n; ++i) v[i] = 0.f;
        return;
    }
    const float s = exp_sub_sum(n, v, m, v);
    scale_row(n, v, 1.f / s);
}

void softmax_rows_f32(int64_t rows, int64_t n, const float* x, const float* add, int64_t add_rows, float* y) {
    parallel_for_range(rows, 4, [&](int64_t r0, int64_t r1) {
        for (int64_t r = r0; r < r1; ++r) {
            float* yr = y + r * n;
            const float* xr = x + r * n;
            if (add) {
                const float* ar = add + (r % add_rows) * n;
                for (int64_t i = 0; i < n; ++i) yr[i] = xr[i] + ar[i];
            } else if (yr != xr) {
                for (int64_t i = 0; i < n; ++i) yr[i] = xr[i];
            }
            softmax_row_inplace_f32(n, yr);
        }
    });
}

void softmax_rows_f32_ref(int64_t rows, int64_t n, const float* x, const float* add, int64_t add_rows, float* y) {
    for (int64_t r = 0; r < rows; ++r) {
        double m = -std::numeric_limits<double>::infinity();
        for (int64_t i = 0; i < n; ++i) {
            double z = (double)x[r * n + i] + (add ? (double)add[(r % add_rows) * n + i] : 0.0);
            m = z > m ? z : m;
        }
        if (m == -std::numeric_limits<double>::infinity()) {
            for (int64_t i = 0; i < n; ++i) y[r * n + i] = 0.f;
            continue;
        }
        double s = 0;
        for (int64_t i = 0; i < n; ++i)
            s += std::exp((double)x[r * n + i] + (add ? (double)add[(r % add_rows) * n + i] : 0.0) - m);
        for (int64_t i = 0; i < n; ++i)
            y[r * n + i] =
                (float)(std::exp((double)x[r * n + i] + (add ? (double)add[(r % add_rows) * n + i] : 0.0) - m) / s);
    }
}

}  // namespace p3d
