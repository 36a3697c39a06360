#pragma once
// Thin SIMD wrapper: one vector type per ISA with the same inline API, picked at compile time.
//   VecScalar (W=1) is always compiled, so every kernel written against the wrapper can be
//   instantiated and tested on the scalar path in any build; Vec256 needs AVX2+FMA; Vec512 needs
//   AVX-512F. `Vec` is the widest one this build targets (P3D_ARCH in CMake).
// Ops: zero, set1, load/store (unaligned), load_n/store_n (first n < W lanes), fma(a,b,c)=a*b+c,
// add, sub, mul, max, min, hsum; stream (non-temporal aligned store) and stream_fence (orders the
// streamed stores before a later plain store, e.g. before the thread leaves its parallel job).
#include <cmath>
#include <cstdint>
#if defined(__AVX2__) || defined(__AVX512F__)
// GCC 12 warns that the _mm512_undefined_ps() operand inside _mm512_max_ps and friends "may be
// used uninitialized" wherever they are inlined; the warning is located in the intrinsics header,
// so it is silenced for that header only.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>
#pragma GCC diagnostic pop
#endif

namespace p3d::simd {

struct VecScalar {
    static constexpr int W = 1;
    float v;
    static VecScalar zero() { return {0.f}; }
    static VecScalar set1(float x) { return {x}; }
    static VecScalar load(const float* p) { return {*p}; }
    static VecScalar load_n(const float* p, int n) { return {n > 0 ? *p : 0.f}; }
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
