// Multi-scale deformable attention core. One query row per work item; per head: softmax of the
// L*P logits, sampling locations, then the four bilinear taps of each sample accumulated into
// Dh-wide vector registers (Dh = 32: two AVX-512, four AVX2 or eight NEON vectors). The tap pass
// is vectorised over samples for L*P = 16 on AVX-512 and for any L*P on NEON. The location arithmetic
// follows ms_deform_attn_core_pytorch's order (ref + off / (W, H), then the CUDA kernel's
// h_im = loc_y * H - 0.5), and the skip rule is the CUDA kernel's.
#include "engine/kernels/deform_attn.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstring>
#include <utility>

#include "engine/check.h"
#include "engine/kernels/softmax.h"
#include "engine/parallel.h"
#include "engine/simd.h"

namespace p3d {

MsdaLevels MsdaLevels::from_hw(const int64_t* hw, int n_levels) {
    P3D_CHECK(n_levels >= 1 && n_levels <= kMax, "deformable attention: ", n_levels, " levels (1..", kMax, ")");
    MsdaLevels lv;
    lv.n = n_levels;
    int64_t s = 0;
    for (int l = 0; l < n_levels; ++l) {
        P3D_CHECK(hw[2 * l] > 0 && hw[2 * l + 1] > 0, "deformable attention: level ", l, " has size ", hw[2 * l],
                  "x", hw[2 * l + 1]);
        lv.h[l] = hw[2 * l];
        lv.w[l] = hw[2 * l + 1];
        lv.start[l] = s;
        s += lv.h[l] * lv.w[l];
    }
    return lv;
}

namespace {

using simd::Vec;
constexpr int W = Vec::W;
constexpr int kMaxLP = 256;  // L * P per head
constexpr int kMaxNV = 8;    // Dh <= kMaxNV * W

// Sampling location of (l, p) for head m in pixel coordinates of level l: (w_im, h_im).
inline void sample_pos(int ref_dim, const float* ref_l, const float* off, float P, float Wl, float Hl, float& w_im,
                       float& h_im) {
    float lx, ly;
    if (ref_dim == 2) {
        lx = ref_l[0] + off[0] / Wl;
        ly = ref_l[1] + off[1] / Hl;
    } else {
        lx = ref_l[0] + off[0] / P * ref_l[2] * 0.5f;
        ly = ref_l[1] + off[1] / P * ref_l[3] * 0.5f;
    }
    w_im = lx * Wl - 0.5f;
    h_im = ly * Hl - 0.5f;
}

// Two passes per head. Pass 1 (head_taps: scalar, branch-free so that no border test is
// mispredicted): for each of the L*P samples, its four taps' value offsets and weights (attention
// weight x bilinear weight); weight 0 and offset 0 for a skipped sample or a tap outside the map.
// Pass 2 (gather_slice): 4*L*P independent gathers of a Dh slice, FMA'd into NV vectors (per
// channel the fma chain of gather_plain, in tap order, on every ISA).
int64_t head_taps(const MsdaShape& s, const MsdaLevels& lv, int64_t v_row, const float* ref, const float* off,
                  const float* a, int64_t m, int64_t* tap_off, float* tap_w) {
    const int64_t L = lv.n, P = s.points;
    const float Pf = (float)P;
    for (int64_t l = 0; l < L; ++l) {
        const int64_t H = lv.h[l], Wd = lv.w[l], st = lv.start[l];
        const float Hf = (float)H, Wf = (float)Wd;
        const float* rl = ref + l * s.ref_dim;
        for (int64_t p = 0; p < P; ++p) {
            const int64_t lp = l * P + p;
            float w_im, h_im;
            sample_pos(s.ref_dim, rl, off + ((m * L + l) * P + p) * 2, Pf, Wf, Hf, w_im, h_im);
            const bool inside = h_im > -1.f && w_im > -1.f && h_im < Hf && w_im < Wf;  // false for NaN
            const float h0f = inside ? std::floor(h_im) : 0.f, w0f = inside ? std::floor(w_im) : 0.f;
            const float lh = inside ? h_im - h0f : 0.f, lw = inside ? w_im - w0f : 0.f;
            const float aw = inside ? a[lp] : 0.f;
            const int64_t h0 = (int64_t)h0f, w0 = (int64_t)w0f;
            const float wy[2] = {(1.f - lh) * aw, lh * aw}, wx[2] = {1.f - lw, lw};
            const bool oky[2] = {h0 >= 0, h0 + 1 < H}, okx[2] = {w0 >= 0, w0 + 1 < Wd};
            for (int t = 0; t < 4; ++t) {
                const int dy = t >> 1, dx = t & 1;
                const bool ok = oky[dy] && okx[dx];
                tap_w[lp * 4 + t] = ok ? wy[dy] * wx[dx] : 0.f;
                tap_off[lp * 4 + t] = ok ? (st + (h0 + dy) * Wd + (w0 + dx)) * v_row : 0;
            }
        }
    }
    return 4 * L * P;
}

#if defined(__AVX512F__)
// head_taps for L*P == 16 (DINO: 4 levels x 4 points) with one AVX-512 vector per quantity: the
// same IEEE operations in the same order as the scalar head_taps (whose multiply-adds GCC's
// default -ffp-contract=fast fuses into FMAs the same way), so both give identical taps. lvl_*
// hold each sample's level constants.
struct Taps16 {
    __m512 wf, hf;             // level W, H as float
    __m512i wi, hi, start;     // level W, H, start token
};
inline int64_t head_taps16(const MsdaShape& s, const Taps16& t, const float* ref, const float* off, const float* a,
                           int64_t v_row, int64_t* tap_off, float* tap_w) {
    const int P = (int)s.points;
    // per-sample reference: sample k uses level k / P
    alignas(64) float rx[16], ry[16], rw[16], rh[16];
    for (int k = 0; k < 16; ++k) {
        const float* rl = ref + (k / P) * s.ref_dim;
        rx[k] = rl[0];
        ry[k] = rl[1];
        rw[k] = s.ref_dim == 4 ? rl[2] : 0.f;
        rh[k] = s.ref_dim == 4 ? rl[3] : 0.f;
    }
    const __m512 o0 = _mm512_loadu_ps(off), o1 = _mm512_loadu_ps(off + 16);
    const __m512i ix = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    const __m512i iy = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    const __m512 ox = _mm512_permutex2var_ps(o0, ix, o1), oy = _mm512_permutex2var_ps(o0, iy, o1);
    __m512 lx, ly;
    if (s.ref_dim == 2) {
        lx = _mm512_add_ps(_mm512_load_ps(rx), _mm512_div_ps(ox, t.wf));
        ly = _mm512_add_ps(_mm512_load_ps(ry), _mm512_div_ps(oy, t.hf));
    } else {
        const __m512 pf = _mm512_set1_ps((float)P), half = _mm512_set1_ps(0.5f);
        lx = _mm512_add_ps(_mm512_load_ps(rx),
                           _mm512_mul_ps(_mm512_mul_ps(_mm512_div_ps(ox, pf), _mm512_load_ps(rw)), half));
        ly = _mm512_add_ps(_mm512_load_ps(ry),
                           _mm512_mul_ps(_mm512_mul_ps(_mm512_div_ps(oy, pf), _mm512_load_ps(rh)), half));
    }
    const __m512 c05 = _mm512_set1_ps(0.5f), m1 = _mm512_set1_ps(-1.f), one = _mm512_set1_ps(1.f);
    const __m512 w_im = _mm512_sub_ps(_mm512_mul_ps(lx, t.wf), c05), h_im = _mm512_sub_ps(_mm512_mul_ps(ly, t.hf), c05);
    const __mmask16 inside = _mm512_cmp_ps_mask(h_im, m1, _CMP_GT_OQ) & _mm512_cmp_ps_mask(w_im, m1, _CMP_GT_OQ) &
                             _mm512_cmp_ps_mask(h_im, t.hf, _CMP_LT_OQ) & _mm512_cmp_ps_mask(w_im, t.wf, _CMP_LT_OQ);
    const __m512 h0f = _mm512_maskz_roundscale_ps(inside, h_im, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
    const __m512 w0f = _mm512_maskz_roundscale_ps(inside, w_im, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
    const __m512 lh = _mm512_maskz_sub_ps(inside, h_im, h0f), lw = _mm512_maskz_sub_ps(inside, w_im, w0f);
    const __m512 aw = _mm512_maskz_loadu_ps(inside, a);
    const __m512i h0 = _mm512_cvttps_epi32(h0f), w0 = _mm512_cvttps_epi32(w0f);
    const __m512i zero = _mm512_setzero_si512(), i1 = _mm512_set1_epi32(1);
    const __mmask16 y0 = _mm512_cmpge_epi32_mask(h0, zero), y1 = _mm512_cmplt_epi32_mask(_mm512_add_epi32(h0, i1), t.hi);
    const __mmask16 x0 = _mm512_cmpge_epi32_mask(w0, zero), x1 = _mm512_cmplt_epi32_mask(_mm512_add_epi32(w0, i1), t.wi);
    const __m512i vr = _mm512_set1_epi32((int32_t)v_row);
    const __m512i base =
        _mm512_mullo_epi32(_mm512_add_epi32(_mm512_add_epi32(t.start, _mm512_mullo_epi32(h0, t.wi)), w0), vr);
    const __m512 hy0 = _mm512_mul_ps(_mm512_sub_ps(one, lh), aw), hy1 = _mm512_mul_ps(lh, aw);
    const __m512 wx0 = _mm512_sub_ps(one, lw);
    alignas(64) float w4[4][16];
    alignas(64) int32_t o4[4][16];
    _mm512_store_ps(w4[0], _mm512_maskz_mul_ps(y0 & x0, hy0, wx0));
    _mm512_store_ps(w4[1], _mm512_maskz_mul_ps(y0 & x1, hy0, lw));
    _mm512_store_ps(w4[2], _mm512_maskz_mul_ps(y1 & x0, hy1, wx0));
    _mm512_store_ps(w4[3], _mm512_maskz_mul_ps(y1 & x1, hy1, lw));
    const __m512i row = _mm512_mullo_epi32(t.wi, vr);
    _mm512_store_si512(o4[0], _mm512_maskz_mov_epi32(y0 & x0, base));
    _mm512_store_si512(o4[1], _mm512_maskz_add_epi32(y0 & x1, base, vr));
    _mm512_store_si512(o4[2], _mm512_maskz_add_epi32(y1 & x0, base, row));
    _mm512_store_si512(o4[3], _mm512_maskz_add_epi32(y1 & x1, base, _mm512_add_epi32(row, vr)));
    for (int k = 0; k < 16; ++k)
        for (int q = 0; q < 4; ++q) {
            tap_w[4 * k + q] = w4[q][k];
            tap_off[4 * k + q] = o4[q][k];
        }
    return 64;
}
#endif

#if defined(__aarch64__) && defined(__ARM_NEON)
// head_taps for any L*P, four samples per NEON vector (the last group padded): the scalar
// head_taps' IEEE operations in the same order, written as the same mul / add / sub expressions so
// that GCC's -ffp-contract=fast fuses both alike (tested bit for bit). int32 offsets, guarded as
// on AVX-512. TapsNeon: each sample's level constants, padded to a multiple of 4 (level 0's).
struct TapsNeon {
    int64_t lp4 = 0;
    int lvl[kMaxLP];
    float wf[kMaxLP], hf[kMaxLP];
    int32_t wi[kMaxLP], hi[kMaxLP], st[kMaxLP];
};
struct RefNeon {  // each sample's reference (x, y, w, h) for one query row
    float rx[kMaxLP], ry[kMaxLP], rw[kMaxLP], rh[kMaxLP];
};
inline void fill_ref_neon(const MsdaShape& s, const TapsNeon& t, const float* ref, RefNeon& r) {
    for (int64_t k = 0; k < t.lp4; ++k) {
        const float* rl = ref + t.lvl[k] * s.ref_dim;
        r.rx[k] = rl[0];
        r.ry[k] = rl[1];
        r.rw[k] = s.ref_dim == 4 ? rl[2] : 0.f;
        r.rh[k] = s.ref_dim == 4 ? rl[3] : 0.f;
    }
}
inline uint32x4_t andm(uint32x4_t a, uint32x4_t b) { return vandq_u32(a, b); }
inline float32x4_t maskz(uint32x4_t m, float32x4_t v) {
    return vreinterpretq_f32_u32(vandq_u32(m, vreinterpretq_u32_f32(v)));
}
inline int32x4_t maskz(uint32x4_t m, int32x4_t v) { return vandq_s32(vreinterpretq_s32_u32(m), v); }
// off: the head's L*P (x, y) offsets; a: its L*P attention weights, readable up to lp4.
int64_t head_taps_neon(const MsdaShape& s, const TapsNeon& t, const RefNeon& rr, int64_t LP, const float* off,
                       const float* a, int64_t v_row, int64_t* tap_off, float* tap_w) {
    const float32x4_t pf = vdupq_n_f32((float)s.points), half = vdupq_n_f32(0.5f), m1 = vdupq_n_f32(-1.f),
                      one = vdupq_n_f32(1.f);
    const int32x4_t vr = vdupq_n_s32((int32_t)v_row), zero = vdupq_n_s32(0), i1 = vdupq_n_s32(1);
    for (int64_t k = 0; k < LP; k += 4) {
        float32x4x2_t o;
        if (k + 4 <= LP) {
            o = vld2q_f32(off + 2 * k);
        } else {
            float b[8] = {0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f};
            std::memcpy(b, off + 2 * k, sizeof(float) * 2 * (size_t)(LP - k));
            o = vld2q_f32(b);
        }
        const float32x4_t wf = vld1q_f32(t.wf + k), hf = vld1q_f32(t.hf + k);
        float32x4_t lx, ly;
        if (s.ref_dim == 2) {
            lx = vaddq_f32(vld1q_f32(rr.rx + k), vdivq_f32(o.val[0], wf));
            ly = vaddq_f32(vld1q_f32(rr.ry + k), vdivq_f32(o.val[1], hf));
        } else {
            lx = vaddq_f32(vld1q_f32(rr.rx + k),
                           vmulq_f32(vmulq_f32(vdivq_f32(o.val[0], pf), vld1q_f32(rr.rw + k)), half));
            ly = vaddq_f32(vld1q_f32(rr.ry + k),
                           vmulq_f32(vmulq_f32(vdivq_f32(o.val[1], pf), vld1q_f32(rr.rh + k)), half));
        }
        const float32x4_t w_im = vsubq_f32(vmulq_f32(lx, wf), half), h_im = vsubq_f32(vmulq_f32(ly, hf), half);
        const uint32x4_t inside = andm(andm(vcgtq_f32(h_im, m1), vcgtq_f32(w_im, m1)),
                                       andm(vcltq_f32(h_im, hf), vcltq_f32(w_im, wf)));  // false for NaN
        const float32x4_t h0f = maskz(inside, vrndmq_f32(h_im)), w0f = maskz(inside, vrndmq_f32(w_im));
        const float32x4_t lh = maskz(inside, vsubq_f32(h_im, h0f)), lw = maskz(inside, vsubq_f32(w_im, w0f));
        const float32x4_t aw = maskz(inside, vld1q_f32(a + k));
        const int32x4_t h0 = vcvtq_s32_f32(h0f), w0 = vcvtq_s32_f32(w0f);  // integral: exact
        const int32x4_t wi = vld1q_s32(t.wi + k);
        const uint32x4_t y0 = vcgeq_s32(h0, zero), y1 = vcltq_s32(vaddq_s32(h0, i1), vld1q_s32(t.hi + k));
        const uint32x4_t x0 = vcgeq_s32(w0, zero), x1 = vcltq_s32(vaddq_s32(w0, i1), wi);
        const int32x4_t base = vmulq_s32(vaddq_s32(vaddq_s32(vld1q_s32(t.st + k), vmulq_s32(h0, wi)), w0), vr);
        const int32x4_t row = vmulq_s32(wi, vr);
        const float32x4_t hy0 = vmulq_f32(vsubq_f32(one, lh), aw), hy1 = vmulq_f32(lh, aw);
        const float32x4_t wx0 = vsubq_f32(one, lw);
        // tap q of sample k at [4k + q]: ST4 interleaves the four tap vectors
        float32x4x4_t w;
        w.val[0] = maskz(andm(y0, x0), vmulq_f32(hy0, wx0));
        w.val[1] = maskz(andm(y0, x1), vmulq_f32(hy0, lw));
        w.val[2] = maskz(andm(y1, x0), vmulq_f32(hy1, wx0));
        w.val[3] = maskz(andm(y1, x1), vmulq_f32(hy1, lw));
        vst4q_f32(tap_w + 4 * k, w);
        const int32x4_t o0 = maskz(andm(y0, x0), base), o1 = maskz(andm(y0, x1), vaddq_s32(base, vr)),
                        o2 = maskz(andm(y1, x0), vaddq_s32(base, row)),
                        o3 = maskz(andm(y1, x1), vaddq_s32(base, vaddq_s32(row, vr)));
        int64x2x4_t q;
        q.val[0] = vmovl_s32(vget_low_s32(o0));
        q.val[1] = vmovl_s32(vget_low_s32(o1));
        q.val[2] = vmovl_s32(vget_low_s32(o2));
        q.val[3] = vmovl_s32(vget_low_s32(o3));
        vst4q_s64(tap_off + 4 * k, q);
        q.val[0] = vmovl_high_s32(o0);
        q.val[1] = vmovl_high_s32(o1);
        q.val[2] = vmovl_high_s32(o2);
        q.val[3] = vmovl_high_s32(o3);
        vst4q_s64(tap_off + 4 * k + 8, q);
    }
    return 4 * LP;
}
#endif

// The value tensor's element types: fp32, or bf16 bits (ms_deform_attn_bf16v) widened exactly.
inline Vec vload(const float* p) { return Vec::load(p); }
inline Vec vload(const uint16_t* p) { return Vec::load_b(p); }
inline Vec vload_n(const float* p, int n) { return Vec::load_n(p, n); }
inline Vec vload_n(const uint16_t* p, int n) { return Vec::load_b_n(p, n); }
inline float widen(float x) { return x; }
inline float widen(uint16_t h) { return simd::bf16_to_float(h); }

// out[0..len) = sum_k tap_w[k] * vh[tap_off[k] + 0..len), len <= NV * W.
template <int NV, class T>
void gather_slice(const T* vh, const int64_t* tap_off, const float* tap_w, int64_t ntap, int64_t len, float* out) {
    Vec acc[NV];
    for (int c = 0; c < NV; ++c) acc[c] = Vec::zero();
    const int last = (int)(len - (int64_t)(NV - 1) * W);
    for (int64_t k = 0; k < ntap; ++k) {
        const T* vp = vh + tap_off[k];
        const Vec wv = Vec::set1(tap_w[k]);
        for (int c = 0; c < NV; ++c) acc[c] = fma(wv, c + 1 < NV ? vload(vp + c * W) : vload_n(vp + c * W, last), acc[c]);
    }
    for (int c = 0; c < NV; ++c) {
        if (c + 1 < NV)
            acc[c].store(out + c * W);
        else
            acc[c].store_n(out + c * W, last);
    }
}

// The plain twin of gather_slice: out[t] = the same fma chain over the taps, one channel at a time.
template <class T>
void gather_plain(const T* vh, const int64_t* tap_off, const float* tap_w, int64_t ntap, int64_t len, float* out) {
    for (int64_t t = 0; t < len; ++t) {
        float acc = 0.f;
        for (int64_t k = 0; k < ntap; ++k) acc = std::fma(tap_w[k], widen(vh[tap_off[k] + t]), acc);
        out[t] = acc;
    }
}

template <class T>
using SliceFn = void (*)(const T*, const int64_t*, const float*, int64_t, int64_t, float*);

#if defined(__aarch64__) && defined(__ARM_NEON)
// gather_slice without a partial vector (NEON has no masked load: VecNeon::load_n is a memcpy,
// and a call per tap would spill the accumulators): out[0..NV*4) by full vectors, the len % 4
// channels left by gather_plain (the same fma chains), NV = len / 4.
template <int NV, class T>
void gather_slice_neon(const T* vh, const int64_t* tap_off, const float* tap_w, int64_t ntap, int64_t len,
                       float* out) {
    if constexpr (NV > 0) {
        // unrolled by pragma: without it GCC 12 also stores the accumulators to the stack every tap
        Vec acc[NV];
#pragma GCC unroll 8
        for (int c = 0; c < NV; ++c) acc[c] = Vec::zero();
        for (int64_t k = 0; k < ntap; ++k) {
            const T* vp = vh + tap_off[k];
            const Vec wv = Vec::set1(tap_w[k]);
#pragma GCC unroll 8
            for (int c = 0; c < NV; ++c) acc[c] = fma(wv, vload(vp + c * W), acc[c]);
        }
#pragma GCC unroll 8
        for (int c = 0; c < NV; ++c) acc[c].store(out + c * W);
    }
    if (len > NV * W) gather_plain(vh + NV * W, tap_off, tap_w, ntap, len - NV * W, out + NV * W);
}

template <class T, int... I>
SliceFn<T> slice_nv(int64_t nv, std::integer_sequence<int, I...>) {  // gather_slice_neon<nv> for nv = 0..8
    static constexpr SliceFn<T> t[] = {gather_slice_neon<I, T>...};
    return t[std::clamp<int64_t>(nv, 0, 8)];
}
template <class T>
SliceFn<T> pick_slice_fn(int64_t len) {
    return slice_nv<T>(len / W, std::make_integer_sequence<int, 9>{});
}
#else
template <class T, int... I>
SliceFn<T> slice_nv(int64_t nv, std::integer_sequence<int, I...>) {  // gather_slice<nv> for nv = 1..8
    static constexpr SliceFn<T> t[] = {gather_slice<I + 1, T>...};
    return t[std::clamp<int64_t>(nv, 1, 8) - 1];
}
template <class T>
SliceFn<T> pick_slice_fn(int64_t len) {
    return slice_nv<T>((len + W - 1) / W, std::make_integer_sequence<int, 8>{});
}
#endif

// plain: the scalar tap pass and gather_plain for every head (the test twin of the vector paths).
template <class T>
void msda_run(const MsdaShape& s, const MsdaLevels& lv, const T* value, const float* ref, const float* offsets,
              const float* logits, float* out, bool plain) {
    const int64_t M = s.heads, L = lv.n, P = s.points, LP = L * P, C = M * s.dh;
    P3D_CHECK(LP <= kMaxLP, "deformable attention: levels*points = ", LP, " > ", kMaxLP);
    P3D_CHECK(s.dh > 0, "deformable attention: head dim ", s.dh);
    // Dh in slices of at most kMaxNV vectors (one slice for Dh <= 128 with AVX-512, 64 with AVX2)
    const int64_t slice = plain ? s.dh : kMaxNV * W;
    const int64_t nslice = (s.dh + slice - 1) / slice;
    const SliceFn<T> full = plain ? gather_plain<T> : pick_slice_fn<T>(slice < s.dh ? slice : s.dh);
    const SliceFn<T> tail = plain ? gather_plain<T> : pick_slice_fn<T>(s.dh - (nslice - 1) * slice);
    const int64_t rows = s.batch * s.lq;
    // int32 offsets in the vector tap paths: one batch's value rows must fit
    [[maybe_unused]] const bool fit32 = lv.tokens() * s.v_st * C < (int64_t(1) << 31);
#if defined(__AVX512F__)
    const bool use16 = !plain && LP == 16 && fit32;
    Taps16 t16{};
    if (use16) {
        alignas(64) float wf[16], hf[16];
        alignas(64) int32_t wi[16], hi[16], st[16];
        for (int k = 0; k < 16; ++k) {
            const int64_t l = k / P;
            wf[k] = (float)lv.w[l];
            hf[k] = (float)lv.h[l];
            wi[k] = (int32_t)lv.w[l];
            hi[k] = (int32_t)lv.h[l];
            st[k] = (int32_t)lv.start[l];
        }
        t16.wf = _mm512_load_ps(wf);
        t16.hf = _mm512_load_ps(hf);
        t16.wi = _mm512_load_si512(wi);
        t16.hi = _mm512_load_si512(hi);
        t16.start = _mm512_load_si512(st);
    }
#elif defined(__aarch64__) && defined(__ARM_NEON)
    const bool useneon = !plain && fit32;
    TapsNeon tn;
    tn.lp4 = (LP + 3) / 4 * 4;
    for (int64_t k = 0; k < tn.lp4; ++k) {
        const int64_t l = k < LP ? k / P : 0;
        tn.lvl[k] = (int)l;
        tn.wf[k] = (float)lv.w[l];
        tn.hf[k] = (float)lv.h[l];
        tn.wi[k] = (int32_t)lv.w[l];
        tn.hi[k] = (int32_t)lv.h[l];
        tn.st[k] = (int32_t)lv.start[l];
    }
#endif
    parallel_for_range(rows, 8, [&](int64_t r0, int64_t r1) {
        float a[kMaxLP], tap_w[4 * kMaxLP];
        int64_t tap_off[4 * kMaxLP];
#if defined(__aarch64__) && defined(__ARM_NEON)
        RefNeon rn;
        for (int64_t k = LP; k < tn.lp4; ++k) a[k] = 0.f;  // the padded lanes of the last group
#endif
        for (int64_t r = r0; r < r1; ++r) {
            const int64_t b = r / s.lq, i = r % s.lq;
            const int64_t row = b * s.q_sb + i * s.q_st;
            const float* rf = ref + row * L * s.ref_dim;
            const float* of = offsets + row * M * LP * 2;
            const float* lg = logits + row * M * LP;
            float* o = out + row * C;
            const T* vb = value + b * s.v_sb * C;
#if defined(__aarch64__) && defined(__ARM_NEON)
            if (useneon) fill_ref_neon(s, tn, rf, rn);
#endif
            for (int64_t m = 0; m < M; ++m) {
                for (int64_t k = 0; k < LP; ++k) a[k] = lg[m * LP + k];
                softmax_row_inplace_f32(LP, a);
#if defined(__AVX512F__)
                const int64_t ntap = use16 ? head_taps16(s, t16, rf, of + m * 32, a, s.v_st * C, tap_off, tap_w)
                                           : head_taps(s, lv, s.v_st * C, rf, of, a, m, tap_off, tap_w);
#elif defined(__aarch64__) && defined(__ARM_NEON)
                const int64_t ntap =
                    useneon ? head_taps_neon(s, tn, rn, LP, of + m * LP * 2, a, s.v_st * C, tap_off, tap_w)
                            : head_taps(s, lv, s.v_st * C, rf, of, a, m, tap_off, tap_w);
#else
                const int64_t ntap = head_taps(s, lv, s.v_st * C, rf, of, a, m, tap_off, tap_w);
#endif
                for (int64_t j = 0; j < nslice; ++j) {
                    const int64_t t0 = j * slice, len = j + 1 < nslice ? slice : s.dh - t0;
                    (j + 1 < nslice ? full : tail)(vb + m * s.dh + t0, tap_off, tap_w, ntap, len, o + m * s.dh + t0);
                }
            }
        }
    });
}

}  // namespace

void ms_deform_attn_f32(const MsdaShape& s, const MsdaLevels& lv, const float* value, const float* ref,
                        const float* offsets, const float* logits, float* out) {
    msda_run(s, lv, value, ref, offsets, logits, out, false);
}

// y = ms_deform_attn_f32's result through the scalar tap pass (head_taps), one fma chain per channel.
void ms_deform_attn_f32_plain(const MsdaShape& s, const MsdaLevels& lv, const float* value, const float* ref,
                              const float* offsets, const float* logits, float* out) {
    msda_run(s, lv, value, ref, offsets, logits, out, true);
}

void ms_deform_attn_bf16v(const MsdaShape& s, const MsdaLevels& lv, const uint16_t* value, const float* ref,
                          const float* offsets, const float* logits, float* out) {
    msda_run(s, lv, value, ref, offsets, logits, out, false);
}

// y = ms_deform_attn_bf16v's result through the scalar tap pass, one fma chain per channel.
void ms_deform_attn_bf16v_plain(const MsdaShape& s, const MsdaLevels& lv, const uint16_t* value, const float* ref,
                                const float* offsets, const float* logits, float* out) {
    msda_run(s, lv, value, ref, offsets, logits, out, true);
}

#if defined(__aarch64__) && !defined(__clang__) && __GNUC__ == 12
// GCC 12's aarch64 vectoriser aborts (internal compiler error in vect_transform_reduction) on the
// double fmax reduction below; the naive twin does not need vectorising.
__attribute__((optimize("no-tree-vectorize")))
#endif
void ms_deform_attn_f32_ref(const MsdaShape& s, const MsdaLevels& lv, const float* value, const float* ref,
                            const float* offsets, const float* logits, float* out) {
    const int64_t M = s.heads, L = lv.n, P = s.points, LP = L * P, dh = s.dh, C = M * dh;
    for (int64_t b = 0; b < s.batch; ++b)
        for (int64_t i = 0; i < s.lq; ++i) {
            const int64_t row = b * s.q_sb + i * s.q_st;
            for (int64_t m = 0; m < M; ++m) {
                // softmax over the head's L*P logits, in double
                double mx = -INFINITY, z = 0, a[kMaxLP];
                for (int64_t k = 0; k < LP; ++k) mx = std::fmax(mx, (double)logits[row * M * LP + m * LP + k]);
                for (int64_t k = 0; k < LP; ++k) z += std::exp((double)logits[row * M * LP + m * LP + k] - mx);
                for (int64_t k = 0; k < LP; ++k) a[k] = std::exp((double)logits[row * M * LP + m * LP + k] - mx) / z;
                for (int64_t t = 0; t < dh; ++t) {
                    double acc = 0;
                    for (int64_t l = 0; l < L; ++l)
                        for (int64_t p = 0; p < P; ++p) {
                            const float* rl = ref + (row * L + l) * s.ref_dim;
                            const float* o = offsets + row * M * LP * 2 + ((m * L + l) * P + p) * 2;
                            float w_im, h_im;
                            sample_pos(s.ref_dim, rl, o, (float)P, (float)lv.w[l], (float)lv.h[l], w_im, h_im);
                            if (!(h_im > -1.f && w_im > -1.f && h_im < (float)lv.h[l] && w_im < (float)lv.w[l]))
                                continue;
                            const int64_t h0 = (int64_t)std::floor(h_im), w0 = (int64_t)std::floor(w_im);
                            const double lh = h_im - (double)h0, lw = w_im - (double)w0;
                            for (int dy = 0; dy < 2; ++dy)
                                for (int dx = 0; dx < 2; ++dx) {
                                    const int64_t y = h0 + dy, x = w0 + dx;
                                    if (y < 0 || y >= lv.h[l] || x < 0 || x >= lv.w[l]) continue;
                                    const double wgt = (dy ? lh : 1 - lh) * (dx ? lw : 1 - lw);
                                    const int64_t tok = lv.start[l] + y * lv.w[l] + x;
                                    acc += a[l * P + p] * wgt *
                                           (double)value[(b * s.v_sb + tok * s.v_st) * C + m * dh + t];
                                }
                        }
                    out[row * C + m * dh + t] = (float)acc;
                }
            }
        }
}

}  // namespace p3d
