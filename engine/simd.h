#pragma once
// Thin SIMD wrapper: one vector type per ISA with the same inline API, picked at compile time.
//   VecScalar (W=1) is always compiled, so every kernel written against the wrapper can be
//   instantiated and tested on the scalar path in any build; Vec256 needs AVX2+FMA; Vec512 needs
//   AVX-512F; VecNeon (W=4, float32x4_t) needs aarch64 (NEON is part of the base ISA there).
//   `Vec` is the widest one this build targets (P3D_ARCH in CMake).
// Ops: zero, set1, load/store (unaligned), load_n/store_n (first n < W lanes), fma(a,b,c)=a*b+c,
// add, sub, mul, max, min, hsum; stream (non-temporal aligned store) and stream_fence (orders the
// streamed stores before a later plain store, e.g. before the thread leaves its parallel job);
// load_h: W IEEE fp16 values (bit patterns) widened to fp32, exactly (fp16 weight storage);
// load_b / load_b_n: W (first n) bfloat16 values widened to fp32, exactly (bits << 16).
// half_to_float / float_to_half: the scalar conversions (round to nearest even), any build.
#include <cmath>
#include <cstdint>
#include <cstring>
#if defined(__AVX2__) || defined(__AVX512F__)
// GCC 12 warns that the _mm512_undefined_ps() operand inside _mm512_max_ps and friends "may be
// used uninitialized" wherever they are inlined; the warning is located in the intrinsics header,
// so it is silenced for that header only.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>
#pragma GCC diagnostic pop
#endif
#if defined(__aarch64__) && defined(__ARM_NEON)
#include <arm_neon.h>
#endif

namespace p3d::simd {

// bfloat16 bits -> float (exact: the top half of the float's bits).
inline float bf16_to_float(uint16_t h) {
    const uint32_t u = (uint32_t)h << 16;
    float f;
    std::memcpy(&f, &u, 4);
    return f;
}

// IEEE binary16 bits -> float (exact: every fp16 value is a normal or zero float).
inline float half_to_float(uint16_t h) {
    const uint32_t sign = (uint32_t)(h & 0x8000u) << 16, e = (h >> 10) & 0x1fu, m = h & 0x3ffu;
    if (e == 0) {  // zero or subnormal: m * 2^-24, exact in float
        const float f = (float)m * 0x1p-24f;
        return sign ? -f : f;
    }
    const uint32_t bits = e == 31 ? sign | 0x7f800000u | (m << 13) : sign | ((e + 112u) << 23) | (m << 13);
    float f;
    std::memcpy(&f, &bits, 4);
    return f;
}
// float -> IEEE binary16 bits, round to nearest even (overflow -> inf, NaN stays NaN).
inline uint16_t float_to_half(float f) {
    uint32_t x;
    std::memcpy(&x, &f, 4);
    const uint32_t sign = (x >> 16) & 0x8000u, ax = x & 0x7fffffffu;
    if (ax > 0x7f800000u) return (uint16_t)(sign | 0x7e00u);
    if (ax >= 0x477ff000u) return (uint16_t)(sign | 0x7c00u);  // >= 65520 (and inf): inf
    if (ax < 0x38800000u) {                                     // below 2^-14: a subnormal half
        float af;
        std::memcpy(&af, &ax, 4);
        return (uint16_t)(sign | (uint32_t)std::nearbyint(af * 0x1p24f));  // exact product; RNE
    }
    const uint32_t r = ax - 0x38000000u;  // exponent rebiased from 127 to 15
    uint32_t h = r >> 13;
    const uint32_t rem = r & 0x1fffu;
    if (rem > 0x1000u || (rem == 0x1000u && (h & 1u))) ++h;
    return (uint16_t)(sign | h);
}

struct VecScalar {
    static constexpr int W = 1;
    float v;
    static VecScalar zero() { return {0.f}; }
    static VecScalar set1(float x) { return {x}; }
    static VecScalar load(const float* p) { return {*p}; }
    static VecScalar load_n(const float* p, int n) { return {n > 0 ? *p : 0.f}; }
    static VecScalar load_h(const uint16_t* p) { return {half_to_float(*p)}; }
    static VecScalar load_b(const uint16_t* p) { return {bf16_to_float(*p)}; }
    static VecScalar load_b_n(const uint16_t* p, int n) { return {n > 0 ? bf16_to_float(*p) : 0.f}; }
    void store(float* p) const { *p = v; }
    void store_n(float* p, int n) const {
        if (n > 0) *p = v;
    }
    // Non-temporal store (aligned to the vector width; no read for ownership). A plain store here.
    void stream(float* p) const { *p = v; }
    float hsum() const { return v; }
    friend VecScalar fma(VecScalar a, VecScalar b, VecScalar c) { return {std::fma(a.v, b.v, c.v)}; }
    friend VecScalar operator+(VecScalar a, VecScalar b) { return {a.v + b.v}; }
    friend VecScalar operator-(VecScalar a, VecScalar b) { return {a.v - b.v}; }
    friend VecScalar operator*(VecScalar a, VecScalar b) { return {a.v * b.v}; }
    friend VecScalar max(VecScalar a, VecScalar b) { return {a.v > b.v ? a.v : b.v}; }
    friend VecScalar min(VecScalar a, VecScalar b) { return {a.v < b.v ? a.v : b.v}; }
};

#if defined(__AVX2__) && defined(__FMA__)
#define P3D_HAVE_VEC256 1
struct Vec256 {
    static constexpr int W = 8;
    __m256 v;
    static __m256i mask(int n) {
        alignas(32) static const int32_t m[16] = {-1, -1, -1, -1, -1, -1, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0};
        return _mm256_loadu_si256(reinterpret_cast<const __m256i*>(m + 8 - n));
    }
    static Vec256 zero() { return {_mm256_setzero_ps()}; }
    static Vec256 set1(float x) { return {_mm256_set1_ps(x)}; }
    static Vec256 load(const float* p) { return {_mm256_loadu_ps(p)}; }
    static Vec256 load_n(const float* p, int n) { return {_mm256_maskload_ps(p, mask(n))}; }
#if defined(__F16C__)
    static Vec256 load_h(const uint16_t* p) { return {_mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p)))}; }
#else
    static Vec256 load_h(const uint16_t* p) {
        alignas(32) float b[8];
        for (int l = 0; l < 8; ++l) b[l] = half_to_float(p[l]);
        return {_mm256_load_ps(b)};
    }
#endif
    static Vec256 load_b(const uint16_t* p) {
        const __m128i h = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p));
        return {_mm256_castsi256_ps(_mm256_slli_epi32(_mm256_cvtepu16_epi32(h), 16))};
    }
    static Vec256 load_b_n(const uint16_t* p, int n) {
        uint16_t b[8] = {};
        if (n > 0) std::memcpy(b, p, sizeof(uint16_t) * (size_t)n);
        return load_b(b);
    }
    void store(float* p) const { _mm256_storeu_ps(p, v); }
    void store_n(float* p, int n) const { _mm256_maskstore_ps(p, mask(n), v); }
    void stream(float* p) const { _mm256_stream_ps(p, v); }  // p 32-byte aligned
    float hsum() const {
        __m128 s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
        s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        s = _mm_add_ss(s, _mm_movehdup_ps(s));
        return _mm_cvtss_f32(s);
    }
    friend Vec256 fma(Vec256 a, Vec256 b, Vec256 c) { return {_mm256_fmadd_ps(a.v, b.v, c.v)}; }
    friend Vec256 operator+(Vec256 a, Vec256 b) { return {_mm256_add_ps(a.v, b.v)}; }
    friend Vec256 operator-(Vec256 a, Vec256 b) { return {_mm256_sub_ps(a.v, b.v)}; }
    friend Vec256 operator*(Vec256 a, Vec256 b) { return {_mm256_mul_ps(a.v, b.v)}; }
    friend Vec256 max(Vec256 a, Vec256 b) { return {_mm256_max_ps(a.v, b.v)}; }
    friend Vec256 min(Vec256 a, Vec256 b) { return {_mm256_min_ps(a.v, b.v)}; }
};
#endif

#if defined(__AVX512F__)
#define P3D_HAVE_VEC512 1
struct Vec512 {
    static constexpr int W = 16;
    __m512 v;
    static __mmask16 mask(int n) { return (__mmask16)((1u << n) - 1u); }
    static Vec512 zero() { return {_mm512_setzero_ps()}; }
    static Vec512 set1(float x) { return {_mm512_set1_ps(x)}; }
    static Vec512 load(const float* p) { return {_mm512_loadu_ps(p)}; }
    static Vec512 load_n(const float* p, int n) { return {_mm512_maskz_loadu_ps(mask(n), p)}; }
    static Vec512 load_h(const uint16_t* p) { return {_mm512_cvtph_ps(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(p)))}; }
    static Vec512 widen_b(__m256i h) { return {_mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(h), 16))}; }
    static Vec512 load_b(const uint16_t* p) { return widen_b(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(p))); }
#if defined(__AVX512BW__) && defined(__AVX512VL__)
    static Vec512 load_b_n(const uint16_t* p, int n) { return widen_b(_mm256_maskz_loadu_epi16(mask(n), p)); }
#else
    static Vec512 load_b_n(const uint16_t* p, int n) {
        uint16_t b[16] = {};
        if (n > 0) std::memcpy(b, p, sizeof(uint16_t) * (size_t)n);
        return load_b(b);
    }
#endif
    void store(float* p) const { _mm512_storeu_ps(p, v); }
    void store_n(float* p, int n) const { _mm512_mask_storeu_ps(p, mask(n), v); }
    void stream(float* p) const { _mm512_stream_ps(p, v); }  // p 64-byte aligned
    float hsum() const { return _mm512_reduce_add_ps(v); }
    friend Vec512 fma(Vec512 a, Vec512 b, Vec512 c) { return {_mm512_fmadd_ps(a.v, b.v, c.v)}; }
    friend Vec512 operator+(Vec512 a, Vec512 b) { return {_mm512_add_ps(a.v, b.v)}; }
    friend Vec512 operator-(Vec512 a, Vec512 b) { return {_mm512_sub_ps(a.v, b.v)}; }
    friend Vec512 operator*(Vec512 a, Vec512 b) { return {_mm512_mul_ps(a.v, b.v)}; }
    friend Vec512 max(Vec512 a, Vec512 b) { return {_mm512_max_ps(a.v, b.v)}; }
    friend Vec512 min(Vec512 a, Vec512 b) { return {_mm512_min_ps(a.v, b.v)}; }
};
using Vec = Vec512;
constexpr const char* kIsa = "avx512";
#elif defined(__aarch64__) && defined(__ARM_NEON)
#define P3D_HAVE_VECNEON 1
// aarch64 NEON, 4 fp32 lanes. fma is the fused vfmaq_f32 (one rounding, as std::fma in VecScalar),
// so kernels that promise scalar-identical sums keep that promise. NEON has no masked loads:
// load_n / store_n go through a 4-float buffer and touch only the first n floats of p.
struct VecNeon {
    static constexpr int W = 4;
    float32x4_t v;
    static VecNeon zero() { return {vdupq_n_f32(0.f)}; }
    static VecNeon set1(float x) { return {vdupq_n_f32(x)}; }
    static VecNeon load(const float* p) { return {vld1q_f32(p)}; }
    static VecNeon load_n(const float* p, int n) {
        float b[4] = {0.f, 0.f, 0.f, 0.f};
        if (n > 0) std::memcpy(b, p, sizeof(float) * (size_t)n);
        return {vld1q_f32(b)};
    }
    static VecNeon load_h(const uint16_t* p) { return {vcvt_f32_f16(vreinterpret_f16_u16(vld1_u16(p)))}; }
    static VecNeon load_b(const uint16_t* p) { return {vreinterpretq_f32_u32(vshll_n_u16(vld1_u16(p), 16))}; }
    static VecNeon load_b_n(const uint16_t* p, int n) {
        uint16_t b[4] = {0, 0, 0, 0};
        if (n > 0) std::memcpy(b, p, sizeof(uint16_t) * (size_t)n);
        return load_b(b);
    }
    void store(float* p) const { vst1q_f32(p, v); }
    void store_n(float* p, int n) const {
        float b[4];
        vst1q_f32(b, v);
        if (n > 0) std::memcpy(p, b, sizeof(float) * (size_t)n);
    }
    // No non-temporal fp32 vector store worth having here (STNP is a pair hint): a plain store.
    void stream(float* p) const { vst1q_f32(p, v); }
    float hsum() const { return vaddvq_f32(v); }
    friend VecNeon fma(VecNeon a, VecNeon b, VecNeon c) { return {vfmaq_f32(c.v, a.v, b.v)}; }
    // fma(set1(lane L of q), b, c) as one FMLA by element (the same single rounding).
    template <int L>
    static VecNeon fma_lane(VecNeon q, VecNeon b, VecNeon c) {
        return {vfmaq_laneq_f32(c.v, b.v, q.v, L)};
    }
    friend VecNeon operator+(VecNeon a, VecNeon b) { return {vaddq_f32(a.v, b.v)}; }
    friend VecNeon operator-(VecNeon a, VecNeon b) { return {vsubq_f32(a.v, b.v)}; }
    friend VecNeon operator*(VecNeon a, VecNeon b) { return {vmulq_f32(a.v, b.v)}; }
    // max/min with the scalar path's NaN rule (a > b ? a : b picks b when either is NaN), not
    // FMAX's NaN propagation: maxpool and ReLU results stay identical to VecScalar.
    friend VecNeon max(VecNeon a, VecNeon b) { return {vbslq_f32(vcgtq_f32(a.v, b.v), a.v, b.v)}; }
    friend VecNeon min(VecNeon a, VecNeon b) { return {vbslq_f32(vcltq_f32(a.v, b.v), a.v, b.v)}; }
};
using Vec = VecNeon;
constexpr const char* kIsa = "neon";
#elif defined(P3D_HAVE_VEC256)
using Vec = Vec256;
constexpr const char* kIsa = "avx2";
#else
using Vec = VecScalar;
constexpr const char* kIsa = "scalar";
#endif

inline void stream_fence() {
#if defined(__AVX2__) || defined(__AVX512F__)
    _mm_sfence();
#endif
}

}  // namespace p3d::simd
