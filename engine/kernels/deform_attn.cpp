// Multi-scale deformable attention core. One query row per work item; per head: softmax of the
// L*P logits, sampling locations, then the four bilinear taps of each sample accumulated into
// Dh-wide vector registers (Dh = 32: two AVX-512 or four AVX2 vectors). The location arithmetic
// follows ms_deform_attn_core_pytorch's order (ref + off / (W, H), then the CUDA kernel's
// h_im = loc_y * H - 0.5), and the skip rule is the CUDA kernel's.
#include "engine/kernels/deform_attn.h"

#include <cassert>
#include <cmath>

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
// Pass 2 (gather_slice): 4*L*P independent gathers of a Dh slice, FMA'd into NV vectors.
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

// out[0..len) = sum_k tap_w[k] * vh[tap_off[k] + 0..len), len <= NV * W.
template <int NV>
void gather_slice(const float* vh, const int64_t* tap_off, const float* tap_w, int64_t ntap, int64_t len, float* out) {
    Vec acc[NV];
    for (int c = 0; c < NV; ++c) acc[c] = Vec::zero();
    const int last = (int)(len - (int64_t)(NV - 1) * W);
    for (int64_t k = 0; k < ntap; ++k) {
        const float* vp = vh + tap_off[k];
        const Vec wv = Vec::set1(tap_w[k]);
        for (int c = 0; c < NV; ++c)
            acc[c] = fma(wv, c + 1 < NV ? Vec::load(vp + c * W) : Vec::load_n(vp + c * W, last), acc[c]);
    }
    for (int c = 0; c < NV; ++c) {
        if (c + 1 < NV)
            acc[c].store(out + c * W);
        else
            acc[c].store_n(out + c * W, last);
    }
}

using SliceFn = void (*)(const float*, const int64_t*, const float*, int64_t, int64_t, float*);

SliceFn pick_slice_fn(int64_t len) {
    switch ((len + W - 1) / W) {
        case 1: return gather_slice<1>;
        case 2: return gather_slice<2>;
        case 3: return gather_slice<3>;
        case 4: return gather_slice<4>;
        case 5: return gather_slice<5>;
        case 6: return gather_slice<6>;
        case 7: return gather_slice<7>;
        default: return gather_slice<8>;
    }
}

}  // namespace

void ms_deform_attn_f32(const MsdaShape& s, const MsdaLevels& lv, const float* value, const float* ref,
                        const float* offsets, const float* logits, float* out) {
    const int64_t M = s.heads, L = lv.n, P = s.points, LP = L * P, C = M * s.dh;
    P3D_CHECK(LP <= kMaxLP, "deformable attention: levels*points = ", LP, " > ", kMaxLP);
    P3D_CHECK(s.dh > 0, "deformable attention: head dim ", s.dh);
    // Dh in slices of at most kMaxNV vectors (one slice for Dh <= 128 with AVX-512, 64 with AVX2)
    const int64_t slice = kMaxNV * W;
    const int64_t nslice = (s.dh + slice - 1) / slice;
    const SliceFn full = pick_slice_fn(slice < s.dh ? slice : s.dh);
    const SliceFn tail = pick_slice_fn(s.dh - (nslice - 1) * slice);
    const int64_t rows = s.batch * s.lq;
    parallel_for_range(rows, 8, [&](int64_t r0, int64_t r1) {
        float a[kMaxLP], tap_w[4 * kMaxLP];
        int64_t tap_off[4 * kMaxLP];
        for (int64_t r = r0; r < r1; ++r) {
            const int64_t b = r / s.lq, i = r % s.lq;
            const int64_t row = b * s.q_sb + i * s.q_st;
            const float* rf = ref + row * L * s.ref_dim;
            const float* of = offsets + row * M * LP * 2;
            const float* lg = logits + row * M * LP;
            float* o = out + row * C;
            const float* vb = value + b * s.v_sb * C;
            for (int64_t m = 0; m < M; ++m) {
                for (int64_t k = 0; k < LP; ++k) a[k] = lg[m * LP + k];
                softmax_row_inplace_f32(LP, a);
                const int64_t ntap = head_taps(s, lv, s.v_st * C, rf, of, a, m, tap_off, tap_w);
                for (int64_t j = 0; j < nslice; ++j) {
                    const int64_t t0 = j * slice, len = j + 1 < nslice ? slice : s.dh - t0;
                    (j + 1 < nslice ? full : tail)(vb + m * s.dh + t0, tap_off, tap_w, ntap, len, o + m * s.dh + t0);
                }
            }
        }
    });
}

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
