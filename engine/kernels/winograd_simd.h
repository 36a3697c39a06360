#pragma once
// Internal to winograd.cpp: the vector moves of the F(4x4, 3x3) and F(6x6, 3x3) transforms
// (TM = 4 or 6). Lanes are tiles.
//   wino_gather:          d[l] = p[idx[l]] under a lane mask (any tile layout)
//   wino_load_row:        d[j][l] = p[TM*l + j], j < TM + 2, from one contiguous input row (side-by-side tiles)
//   wino_blend:           lane select
//   wino_rows_to_pixels:  out[TM*l + j] = o[j][l] (one output row of W tiles in pixel order)
//   wino_store_run:       y = act(v + bias + res) over a run of <= 16 output pixels
// Each has a plain generic version (the twin); AVX2 / AVX-512 / NEON specialisations are
// shuffles of the same data (bit-identical: no arithmetic).
#include <algorithm>
#include <cstdint>
#include <type_traits>

#include "engine/kernels/act.h"
#include "engine/simd.h"

namespace p3d {

// 4x4 transpose inside every 128-bit lane: o[j] lane-quad k = (x0[4k+j], x1[4k+j], x2[4k+j], x3[4k+j]).
#ifdef P3D_HAVE_VEC256
static inline void wino_tr4_lanes(__m256 x0, __m256 x1, __m256 x2, __m256 x3, __m256* o) {
    const __m256 t0 = _mm256_unpacklo_ps(x0, x1), t1 = _mm256_unpackhi_ps(x0, x1);
    const __m256 t2 = _mm256_unpacklo_ps(x2, x3), t3 = _mm256_unpackhi_ps(x2, x3);
    o[0] = _mm256_shuffle_ps(t0, t2, 0x44), o[1] = _mm256_shuffle_ps(t0, t2, 0xEE);
    o[2] = _mm256_shuffle_ps(t1, t3, 0x44), o[3] = _mm256_shuffle_ps(t1, t3, 0xEE);
}
#endif
#ifdef P3D_HAVE_VEC512
static inline void wino_tr4_lanes(__m512 x0, __m512 x1, __m512 x2, __m512 x3, __m512* o) {
    const __m512 t0 = _mm512_unpacklo_ps(x0, x1), t1 = _mm512_unpackhi_ps(x0, x1);
    const __m512 t2 = _mm512_unpacklo_ps(x2, x3), t3 = _mm512_unpackhi_ps(x2, x3);
    o[0] = _mm512_shuffle_ps(t0, t2, 0x44), o[1] = _mm512_shuffle_ps(t0, t2, 0xEE);
    o[2] = _mm512_shuffle_ps(t1, t3, 0x44), o[3] = _mm512_shuffle_ps(t1, t3, 0xEE);
}
#endif

// d[l] = mask bit l ? p[idx[l]] : 0 for the W lanes (tiles) of a vector. Plain: a lane loop
// (VecNeon: NEON has no gather).
template <class V>
static inline V wino_gather(const float* p, const int32_t* idx, uint32_t m) {
    alignas(64) float b[V::W];
    for (int l = 0; l < V::W; ++l) b[l] = (m >> l & 1u) ? p[idx[l]] : 0.f;
    return V::load(b);
}
template <>
inline simd::VecScalar wino_gather<simd::VecScalar>(const float* p, const int32_t* idx, uint32_t m) {
    return {(m & 1u) ? p[idx[0]] : 0.f};
}
#ifdef P3D_HAVE_VEC256
template <>
inline simd::Vec256 wino_gather<simd::Vec256>(const float* p, const int32_t* idx, uint32_t m) {
    const __m256i bits = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
    const __m256i on = _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32((int)m), bits), bits);
    const __m256i vi = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(idx));
    return {_mm256_mask_i32gather_ps(_mm256_setzero_ps(), p, vi, _mm256_castsi256_ps(on), 4)};
}
#endif
#ifdef P3D_HAVE_VEC512
template <>
inline simd::Vec512 wino_gather<simd::Vec512>(const float* p, const int32_t* idx, uint32_t m) {
    const __m512i vi = _mm512_loadu_si512(idx);
    return {_mm512_mask_i32gather_ps(_mm512_setzero_ps(), (__mmask16)m, vi, p, 4)};
}
#endif

// out[4l + j] = o[j] lane l (l < W, j < 4): one output row of W tiles in pixel order.
template <class V>
static inline void wino_rows_to_pixels4(const V* o, float* out) {
    for (int j = 0; j < 4; ++j) {
        alignas(64) float b[V::W];
        o[j].store(b);
        for (int l = 0; l < V::W; ++l) out[4 * l + j] = b[l];
    }
}
#ifdef P3D_HAVE_VEC256
template <>
inline void wino_rows_to_pixels4<simd::Vec256>(const simd::Vec256* o, float* out) {
    // 4x4 transposes inside each 128-bit half (tiles 0|4, 1|5, 2|6, 3|7), then the halves regrouped
    __m256 q[4];
    wino_tr4_lanes(o[0].v, o[1].v, o[2].v, o[3].v, q);
    const __m256 a = q[0], b = q[1], c = q[2], d = q[3];
    _mm256_storeu_ps(out, _mm256_permute2f128_ps(a, b, 0x20));
    _mm256_storeu_ps(out + 8, _mm256_permute2f128_ps(c, d, 0x20));
    _mm256_storeu_ps(out + 16, _mm256_permute2f128_ps(a, b, 0x31));
    _mm256_storeu_ps(out + 24, _mm256_permute2f128_ps(c, d, 0x31));
}
#endif
#ifdef P3D_HAVE_VEC512
template <>
inline void wino_rows_to_pixels4<simd::Vec512>(const simd::Vec512* o, float* out) {
    // 128-bit chunk k of a/b/c/d holds tile 4k + 0/1/2/3 (its 4 columns)
    __m512 q[4];
    wino_tr4_lanes(o[0].v, o[1].v, o[2].v, o[3].v, q);
    const __m512 a = q[0], b = q[1], c = q[2], d = q[3];
    const __m512 ab02 = _mm512_shuffle_f32x4(a, b, 0x88), cd02 = _mm512_shuffle_f32x4(c, d, 0x88);  // tiles 0 8 1 9 | 2 10 3 11
    const __m512 ab13 = _mm512_shuffle_f32x4(a, b, 0xDD), cd13 = _mm512_shuffle_f32x4(c, d, 0xDD);  // 4 12 5 13 | 6 14 7 15
    _mm512_storeu_ps(out, _mm512_shuffle_f32x4(ab02, cd02, 0x88));
    _mm512_storeu_ps(out + 16, _mm512_shuffle_f32x4(ab13, cd13, 0x88));
    _mm512_storeu_ps(out + 32, _mm512_shuffle_f32x4(ab02, cd02, 0xDD));
    _mm512_storeu_ps(out + 48, _mm512_shuffle_f32x4(ab13, cd13, 0xDD));
}
#endif

// y[0:n] = act(v[0:n] + bias + res[0:n]) for one run of n <= 16 output pixels (res may be null);
// the same operations in the same order as the scalar path.
template <class V>
static inline void wino_store_run(const float* v, int n, float bias, const float* res, Act act, float* y) {
    const V bv = V::set1(bias);
    for (int o = 0; o < 16 && o < n; o += V::W) {
        const int c = std::min(V::W, n - o);
        V x = (c == V::W ? V::load(v + o) : V::load_n(v + o, c)) + bv;
        if (res) x = x + (c == V::W ? V::load(res + o) : V::load_n(res + o, c));
        if (act == Act::relu) x = max(x, V::zero());
        if (c == V::W)
            x.store(y + o);
        else
            x.store_n(y + o, c);
    }
}

// Side-by-side tiles load their 6x6 patches from contiguous input rows: lane l of a run reads
// row[4l + j], j = 0..5. wino_load_row deinterleaves 4W+2 consecutive floats into d[j][l] =
// p[4l + j]; elements outside [lo, hi) read as zero (masked loads: padding, and nothing outside
// the run is touched). Runs of tiles across tile rows use two loads blended by lane.
template <class V>
static inline void wino_load_row4(const float* p, int lo, int hi, V* d) {  // generic (unused below W = 8)
    for (int j = 0; j < 6; ++j) {
        alignas(64) float b[V::W];
        for (int l = 0; l < V::W; ++l) b[l] = (4 * l + j >= lo && 4 * l + j < hi) ? p[4 * l + j] : 0.f;
        d[j] = V::load(b);
    }
}
template <class V>
static inline V wino_blend(uint32_t m, V a, V b) {  // lanes in m from b, the rest from a
    alignas(64) float x[V::W], y[V::W];
    a.store(x);
    b.store(y);
    for (int l = 0; l < V::W; ++l)
        if (m >> l & 1u) x[l] = y[l];
    return V::load(x);
}
#ifdef P3D_HAVE_VEC256
static inline __m256 wino_range8(const float* p, int a, int b) {  // lanes [a, b) of p[0:8]
    const __m256i idx = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    const __m256i on = _mm256_andnot_si256(_mm256_cmpgt_epi32(_mm256_set1_epi32(a), idx),
                                           _mm256_cmpgt_epi32(_mm256_set1_epi32(b), idx));
    return _mm256_maskload_ps(p, on);
}
template <>
inline void wino_load_row4<simd::Vec256>(const float* p, int lo, int hi, simd::Vec256* d) {
    __m256 r[5];
    for (int k = 0; k < 5; ++k) r[k] = wino_range8(p + 8 * k, lo - 8 * k, hi - 8 * k);
    // r[k] halves are tiles 2k, 2k+1 (4 floats each); regroup to tiles 0|4, 1|5, 2|6, 3|7
    const __m256 A = _mm256_permute2f128_ps(r[0], r[2], 0x20), B = _mm256_permute2f128_ps(r[0], r[2], 0x31);
    const __m256 C = _mm256_permute2f128_ps(r[1], r[3], 0x20), D = _mm256_permute2f128_ps(r[1], r[3], 0x31);
    __m256 q[4];
    wino_tr4_lanes(A, B, C, D, q);
    for (int j = 0; j < 4; ++j) d[j].v = q[j];
    const __m256i rot = _mm256_setr_epi32(1, 2, 3, 4, 5, 6, 7, 0);  // d4 = d0 shifted one lane, + p[32]
    const __m256 e32 = _mm256_permutevar8x32_ps(r[4], _mm256_setzero_si256());
    const __m256 e33 = _mm256_permutevar8x32_ps(r[4], _mm256_set1_epi32(1));
    d[4].v = _mm256_blend_ps(_mm256_permutevar8x32_ps(d[0].v, rot), e32, 0x80);
    d[5].v = _mm256_blend_ps(_mm256_permutevar8x32_ps(d[1].v, rot), e33, 0x80);
}
template <>
inline simd::Vec256 wino_blend<simd::Vec256>(uint32_t m, simd::Vec256 a, simd::Vec256 b) {
    const __m256i bits = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
    const __m256i on = _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32((int)m), bits), bits);
    return {_mm256_blendv_ps(a.v, b.v, _mm256_castsi256_ps(on))};
}
#endif
#ifdef P3D_HAVE_VEC512
template <>
inline void wino_load_row4<simd::Vec512>(const float* p, int lo, int hi, simd::Vec512* d) {
    __m512 r[5];
    for (int k = 0; k < 5; ++k) {
        const int a = std::clamp(lo - 16 * k, 0, 16), b = std::clamp(hi - 16 * k, 0, 16);
        const __mmask16 m = (__mmask16)(((1u << b) - 1) & ~((1u << a) - 1));
        r[k] = _mm512_maskz_loadu_ps(m, p + 16 * k);
    }
    // chunk c of r[k] is tile 4k + c; regroup to A = tiles 0 4 8 12, B = 1 5 9 13, C, D
    const __m512 u0 = _mm512_shuffle_f32x4(r[0], r[1], 0x88), v0 = _mm512_shuffle_f32x4(r[2], r[3], 0x88);
    const __m512 u1 = _mm512_shuffle_f32x4(r[0], r[1], 0xDD), v1 = _mm512_shuffle_f32x4(r[2], r[3], 0xDD);
    const __m512 A = _mm512_shuffle_f32x4(u0, v0, 0x88), C = _mm512_shuffle_f32x4(u0, v0, 0xDD);
    const __m512 B = _mm512_shuffle_f32x4(u1, v1, 0x88), D = _mm512_shuffle_f32x4(u1, v1, 0xDD);
    __m512 q[4];
    wino_tr4_lanes(A, B, C, D, q);
    for (int j = 0; j < 4; ++j) d[j].v = q[j];
    // d4[l] = p[4l + 4] = d0[l + 1] (lane 15: p[64] = r4[0]); d5 likewise from d1 and p[65]
    const __m512i r4 = _mm512_castps_si512(r[4]);
    d[4].v = _mm512_castsi512_ps(_mm512_alignr_epi32(r4, _mm512_castps_si512(d[0].v), 1));
    d[5].v = _mm512_castsi512_ps(_mm512_alignr_epi32(_mm512_alignr_epi32(r4, r4, 1), _mm512_castps_si512(d[1].v), 1));
}
template <>
inline simd::Vec512 wino_blend<simd::Vec512>(uint32_t m, simd::Vec512 a, simd::Vec512 b) {
    return {_mm512_mask_blend_ps((__mmask16)m, a.v, b.v)};
}
#endif

// A run of lanes [a0, a1) of one tile group whose tiles are side by side in one tile row.
struct WinoRun {
    int a0 = 0, a1 = 0, ih0 = 0, lo = 0, hi = 0;
    int64_t off = 0;  // x offset of the run's first patch origin (top-left, may be in the padding)
};

// F(6x6, 3x3): out[6l + j] = o[j] lane l (j < 6), plain.
template <class V>
static inline void wino_rows_to_pixels6(const V* o, float* out) {
    for (int j = 0; j < 6; ++j) {
        alignas(64) float b[V::W];
        o[j].store(b);
        for (int l = 0; l < V::W; ++l) out[6 * l + j] = b[l];
    }
}

#ifdef P3D_HAVE_VEC512
// Chunk k (16 pixels) of a 96-pixel row: pixel e = 16k + q is tile l = e / 6, column j = e % 6;
// the lane index into the register pair (o[j & ~1], o[j | 1]) is l + 16 (j & 1).
struct Wino6Perm {
    alignas(64) int32_t idx[6][16];
    uint16_t m23[6], m45[6];  // lanes whose column is 2..3 / 4..5
    constexpr Wino6Perm() : idx{}, m23{}, m45{} {
        for (int k = 0; k < 6; ++k)
            for (int q = 0; q < 16; ++q) {
                const int e = 16 * k + q, l = e / 6, j = e % 6;
                idx[k][q] = l + 16 * (j & 1);
                if (j / 2 == 1) m23[k] |= (uint16_t)(1u << q);
                if (j / 2 == 2) m45[k] |= (uint16_t)(1u << q);
            }
    }
};
inline constexpr Wino6Perm kWino6Perm{};
template <>
inline void wino_rows_to_pixels6<simd::Vec512>(const simd::Vec512* o, float* out) {
    for (int k = 0; k < 6; ++k) {
        const __m512i ix = _mm512_load_si512(kWino6Perm.idx[k]);
        __m512 r = _mm512_permutex2var_ps(o[0].v, ix, o[1].v);
        r = _mm512_mask_blend_ps(kWino6Perm.m23[k], r, _mm512_permutex2var_ps(o[2].v, ix, o[3].v));
        r = _mm512_mask_blend_ps(kWino6Perm.m45[k], r, _mm512_permutex2var_ps(o[4].v, ix, o[5].v));
        _mm512_storeu_ps(out + 16 * k, r);
    }
}
// d[j][l] = p[6l + j] (j < 8) from 98 consecutive floats: element e = 6l + j sits in register
// e / 16 of r[0..6]; one index (e mod 32) serves the pairs (r0,r1), (r2,r3), (r4,r5) and r6.
struct Wino6Load {
    alignas(64) int32_t idx[8][16];
    uint16_t m1[8], m2[8], m3[8];  // lanes whose element is in pair 1 / pair 2 / r6
    constexpr Wino6Load() : idx{}, m1{}, m2{}, m3{} {
        for (int j = 0; j < 8; ++j)
            for (int l = 0; l < 16; ++l) {
                const int e = 6 * l + j;
                idx[j][l] = e % 32;
                if (e / 32 == 1) m1[j] |= (uint16_t)(1u << l);
                if (e / 32 == 2) m2[j] |= (uint16_t)(1u << l);
                if (e / 32 == 3) m3[j] |= (uint16_t)(1u << l);
            }
    }
};
inline constexpr Wino6Load kWino6Load{};
static inline void wino_load_row6_512(const float* p, int lo, int hi, simd::Vec512* d) {
    __m512 r[7];
    for (int k = 0; k < 7; ++k) {
        const int a = std::clamp(lo - 16 * k, 0, 16), b = std::clamp(hi - 16 * k, 0, 16);
        const __mmask16 m = (__mmask16)(((1u << b) - 1) & ~((1u << a) - 1));
        r[k] = _mm512_maskz_loadu_ps(m, p + 16 * k);
    }
    for (int j = 0; j < 8; ++j) {
        const __m512i ix = _mm512_load_si512(kWino6Load.idx[j]);
        __m512 v = _mm512_permutex2var_ps(r[0], ix, r[1]);
        v = _mm512_mask_blend_ps(kWino6Load.m1[j], v, _mm512_permutex2var_ps(r[2], ix, r[3]));
        v = _mm512_mask_blend_ps(kWino6Load.m2[j], v, _mm512_permutex2var_ps(r[4], ix, r[5]));
        if (kWino6Load.m3[j]) v = _mm512_mask_blend_ps(kWino6Load.m3[j], v, _mm512_permutexvar_ps(ix, r[6]));
        d[j].v = v;
    }
}
#endif

// Plain row load, the twin of every specialisation: d[j][l] = p[TM*l + j] (j < TM + 2), zero outside [lo, hi).
template <int TM, class V>
static inline void wino_load_row_plain(const float* p, int lo, int hi, V* d) {
    for (int j = 0; j < TM + 2; ++j) {
        alignas(64) float b[V::W];
        for (int l = 0; l < V::W; ++l) b[l] = (TM * l + j >= lo && TM * l + j < hi) ? p[TM * l + j] : 0.f;
        d[j] = V::load(b);
    }
}

#ifdef P3D_HAVE_VECNEON
// NEON, 4 side-by-side tiles: the same data moved by de-interleaving loads (LD4), EXT, UZP and
// ZIP instead of lane loops. A row clipped by the padding (lo > 0 or hi short of the last
// element) takes the plain load; nothing outside [lo, hi) is read.
// F(4x4): d[j][l] = p[4l + j]: LD4 of p[0:16] gives j = 0..3; j = 4, 5 are j = 0, 1 one tile on, + p[16], p[17].
template <>
inline void wino_load_row4<simd::VecNeon>(const float* p, int lo, int hi, simd::VecNeon* d) {
    if (lo > 0 || hi < 18) {
        wino_load_row_plain<4>(p, lo, hi, d);
        return;
    }
    const float32x4x4_t q = vld4q_f32(p);
    for (int j = 0; j < 4; ++j) d[j].v = q.val[j];
    d[4].v = vextq_f32(q.val[0], vdupq_n_f32(p[16]), 1);
    d[5].v = vextq_f32(q.val[1], vdupq_n_f32(p[17]), 1);
}
// F(6x6): d[j][l] = p[6l + j], j < 8. As float pairs P[k] = (p[2k], p[2k+1]), tile l's pair m is
// P[3l + m]: six loads of p[0:24] regrouped into (P[m], P[3+m]) | (P[6+m], P[9+m]), UZP1 / UZP2 split
// the pair halves (j = 2m, 2m+1); j = 6, 7 are j = 0, 1 one tile on, + p[24], p[25].
static inline void wino_load_row6_neon(const float* p, int lo, int hi, simd::VecNeon* d) {
    if (lo > 0 || hi < 26) {
        wino_load_row_plain<6>(p, lo, hi, d);
        return;
    }
    float64x2_t r[6];
    for (int k = 0; k < 6; ++k) r[k] = vreinterpretq_f64_f32(vld1q_f32(p + 4 * k));
    for (int h = 0; h < 2; ++h) {  // tiles 2h, 2h+1 from r[3h .. 3h+2] = P[6h .. 6h+5]
        const float64x2_t* x = r + 3 * h;
        const float64x2_t g0 = vcopyq_laneq_f64(x[0], 1, x[1], 1);  // (P[6h], P[6h+3])
        const float64x2_t g1 = vextq_f64(x[0], x[2], 1);           // (P[6h+1], P[6h+4])
        const float64x2_t g2 = vcopyq_laneq_f64(x[1], 1, x[2], 1);  // (P[6h+2], P[6h+5])
        r[3 * h] = g0, r[3 * h + 1] = g1, r[3 * h + 2] = g2;
    }
    for (int m = 0; m < 3; ++m) {
        const float32x4_t a = vreinterpretq_f32_f64(r[m]), b = vreinterpretq_f32_f64(r[3 + m]);
        d[2 * m].v = vuzp1q_f32(a, b);
        d[2 * m + 1].v = vuzp2q_f32(a, b);
    }
    d[6].v = vextq_f32(d[0].v, vdupq_n_f32(p[24]), 1);
    d[7].v = vextq_f32(d[1].v, vdupq_n_f32(p[25]), 1);
}
template <>
inline simd::VecNeon wino_blend<simd::VecNeon>(uint32_t m, simd::VecNeon a, simd::VecNeon b) {
    const uint32x4_t bits = {1u, 2u, 4u, 8u};
    return {vbslq_f32(vtstq_u32(vdupq_n_u32(m), bits), b.v, a.v)};
}
// out[4l + j] = o[j][l]: one ST4.
template <>
inline void wino_rows_to_pixels4<simd::VecNeon>(const simd::VecNeon* o, float* out) {
    const float32x4x4_t t = {{o[0].v, o[1].v, o[2].v, o[3].v}};
    vst4q_f32(out, t);
}
// out[6l + j] = o[j][l], j < 6: ZIP the column pairs (o[2m], o[2m+1]) into float pairs per tile,
// then regroup the pairs into pixel order (3 pairs per tile).
template <>
inline void wino_rows_to_pixels6<simd::VecNeon>(const simd::VecNeon* o, float* out) {
    for (int h = 0; h < 2; ++h) {  // tiles 2h, 2h+1
        float64x2_t z[3];
        for (int m = 0; m < 3; ++m)
            z[m] = vreinterpretq_f64_f32(h == 0 ? vzip1q_f32(o[2 * m].v, o[2 * m + 1].v)
                                                : vzip2q_f32(o[2 * m].v, o[2 * m + 1].v));
        float* q = out + 12 * h;
        vst1q_f32(q, vreinterpretq_f32_f64(vzip1q_f64(z[0], z[1])));
        vst1q_f32(q + 4, vreinterpretq_f32_f64(vcopyq_laneq_f64(z[2], 1, z[0], 1)));
        vst1q_f32(q + 8, vreinterpretq_f32_f64(vzip2q_f64(z[1], z[2])));
    }
}
#endif

// The tile-size dispatch used by winograd.cpp.
template <int TM, class V>
static inline void wino_rows_to_pixels(const V* o, float* out) {
    if constexpr (TM == 4)
        wino_rows_to_pixels4<V>(o, out);
    else
        wino_rows_to_pixels6<V>(o, out);
}
// Whether side-by-side tiles load their rows with wino_load_row (else gathers).
template <int TM, class V>
constexpr bool wino_row_loads() {
#ifdef P3D_HAVE_VECNEON
    if constexpr (std::is_same_v<V, simd::VecNeon>) return true;
#endif
    return TM == 4 ? V::W >= 8 : V::W == 16;
}
template <int TM, class V>
static inline void wino_load_row(const float* p, int lo, int hi, V* d) {
    if constexpr (TM == 4) {
        wino_load_row4<V>(p, lo, hi, d);
#ifdef P3D_HAVE_VEC512
    } else if constexpr (std::is_same_v<V, simd::Vec512>) {
        wino_load_row6_512(p, lo, hi, d);
#endif
#ifdef P3D_HAVE_VECNEON
    } else if constexpr (std::is_same_v<V, simd::VecNeon>) {
        wino_load_row6_neon(p, lo, hi, d);
#endif
    } else {
        wino_load_row_plain<TM, V>(p, lo, hi, d);
    }
}

}  // namespace p3d
