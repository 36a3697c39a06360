#include "engine/kernels/deform_conv2d.h"

#include <cassert>
#include <cmath>
#include <cstring>

#include "engine/parallel.h"
#include "engine/simd.h"

namespace p3d {

namespace {

constexpr int kTile = 32;  // output pixels per work item (2 AVX-512 vectors, 4 AVX2, 32 scalar)

// One bilinear sample: 4 neighbour offsets inside the channel plane and their weights (0 for a
// neighbour outside the map, whose index is then clamped to 0 so the load stays in bounds).
struct Sample {
    int32_t i[4];
    float w[4];
};

inline void make_sample(float y, float x, int H, int W, Sample& s) {
    for (int q = 0; q < 4; ++q) {
        s.i[q] = 0;
        s.w[q] = 0.f;
    }
    if (!(y > -1.f && x > -1.f && y < (float)H && x < (float)W)) return;  // also rejects NaN
    const float fy = std::floor(y), fx = std::floor(x);
    const int y0 = (int)fy, x0 = (int)fx, y1 = y0 + 1, x1 = x0 + 1;
    const float ly = y - fy, lx = x - fx, hy = 1.f - ly, hx = 1.f - lx;
    const bool vy0 = y0 >= 0, vy1 = y1 <= H - 1, vx0 = x0 >= 0, vx1 = x1 <= W - 1;
    if (vy0 && vx0) s.i[0] = y0 * W + x0, s.w[0] = hy * hx;
    if (vy0 && vx1) s.i[1] = y0 * W + x1, s.w[1] = hy * lx;
    if (vy1 && vx0) s.i[2] = y1 * W + x0, s.w[2] = ly * hx;
    if (vy1 && vx1) s.i[3] = y1 * W + x1, s.w[3] = ly * lx;
}

inline float gather(const float* xc, const Sample& s) {
    return s.w[0] * xc[s.i[0]] + s.w[1] * xc[s.i[1]] + s.w[2] * xc[s.i[2]] + s.w[3] * xc[s.i[3]];
}

// C[r, 0:kTile] = sum_k A[r*lda + k] * B[k*kTile + 0:kTile] for MR rows; B rows are kTile wide.
template <class V, int MR>
inline void micro(int K, const float* A, int64_t lda, const float* B, float* C /* [MR][kTile] */) {
    constexpr int NV = kTile / V::W;
    V acc[MR][NV];
    for (int r = 0; r < MR; ++r)
        for (int v = 0; v < NV; ++v) acc[r][v] = V::zero();
    for (int k = 0; k < K; ++k) {
        V b[NV];
        for (int v = 0; v < NV; ++v) b[v] = V::load(B + (int64_t)k * kTile + v * V::W);
        for (int r = 0; r < MR; ++r) {
            const V a = V::set1(A[r * lda + k]);
            for (int v = 0; v < NV; ++v) acc[r][v] = fma(a, b[v], acc[r][v]);
        }
    }
    for (int r = 0; r < MR; ++r)
        for (int v = 0; v < NV; ++v) acc[r][v].store(C + r * kTile + v * V::W);
}

template <class V>
constexpr int rows_per_block() {
    return V::W >= 16 ? 6 : (V::W >= 8 ? 3 : 4);
}

template <class V>
void deform_conv2d_impl(const DeformConv2dShape& s, const float* x, const float* offset, const float* w, float* y,
                        Arena& scratch) {
    const int H = s.h, W = s.w, OH = s.oh(), OW = s.ow(), KK = s.kh * s.kw;
    const int cpg = s.cin / s.groups, opg = s.cout / s.groups;
    const int64_t npix = (int64_t)OH * OW, ntiles = (npix + kTile - 1) / kTile;
    const int64_t col_floats = (int64_t)s.cin * KK * kTile;
    const int64_t samp_floats = (int64_t)KK * kTile * (int64_t)(sizeof(Sample) / sizeof(float));
    constexpr int MR = rows_per_block<V>();
    const int64_t per_thread = col_floats + samp_floats + MR * kTile;
    const int nt = num_threads();
    Tensor buf = scratch.alloc({(int64_t)nt, per_thread});  // before the parallel region
    float* base = buf.data();
    const int64_t K = (int64_t)cpg * KK;

    parallel_for((int64_t)s.n * ntiles, [&](int64_t job) {
        const int n = (int)(job / ntiles);
        const int64_t p0 = (job % ntiles) * kTile;
        const int np = (int)(npix - p0 < kTile ? npix - p0 : kTile);
        float* col = base + (int64_t)thread_index() * per_thread;
        Sample* samp = reinterpret_cast<Sample*>(col + col_floats);
        float* ctile = col + col_floats + samp_floats;
        const float* off = offset + (int64_t)n * 2 * KK * npix;
        // 1. sampling points of every (tap, pixel), shared by all channels
        for (int k = 0; k < KK; ++k) {
            const int i = k / s.kw, j = k % s.kw;
            for (int p = 0; p < kTile; ++p) {
                Sample& sm = samp[k * kTile + p];
                if (p >= np) {
                    make_sample(-2.f, -2.f, H, W, sm);  // padding column: all weights 0
                    continue;
                }
                const int64_t pix = p0 + p;
                const int oh = (int)(pix / OW), ow = (int)(pix % OW);
                const float yy = (float)(oh * s.sh - s.ph + i * s.dh) + off[(2 * k) * npix + pix];
                const float xx = (float)(ow * s.sw - s.pw + j * s.dw) + off[(2 * k + 1) * npix + pix];
                make_sample(yy, xx, H, W, sm);
            }
        }
        // 2. bilinear im2col: col[(ci*KK + k) * kTile + p]
        for (int ci = 0; ci < s.cin; ++ci) {
            const float* xc = x + ((int64_t)n * s.cin + ci) * H * W;
            float* cc = col + (int64_t)ci * KK * kTile;
            for (int k = 0; k < KK * kTile; ++k) cc[k] = gather(xc, samp[k]);
        }
        // 3. per group: Y[o, tile] = W[o, cpg*KK] x col[group rows, tile]
        for (int g = 0; g < s.groups; ++g) {
            const float* B = col + (int64_t)g * K * kTile;
            int o = 0;
            for (; o + MR <= opg; o += MR) {
                const int co = g * opg + o;
                micro<V, MR>((int)K, w + (int64_t)co * K, K, B, ctile);
                for (int r = 0; r < MR; ++r)
                    std::memcpy(y + ((int64_t)n * s.cout + co + r) * npix + p0, ctile + r * kTile, sizeof(float) * np);
            }
            for (; o < opg; ++o) {
                const int co = g * opg + o;
                micro<V, 1>((int)K, w + (int64_t)co * K, K, B, ctile);
                std::memcpy(y + ((int64_t)n * s.cout + co) * npix + p0, ctile, sizeof(float) * np);
            }
        }
    });
}

void check_shape(const DeformConv2dShape& s) {
    assert(s.cin > 0 && s.cout > 0 && s.groups > 0 && s.cin % s.groups == 0 && s.cout % s.groups == 0);
    assert(s.oh() > 0 && s.ow() > 0);
    (void)s;
}

}  // namespace

void deform_conv2d_nchw_f32(const DeformConv2dShape& s, const float* x, const float* offset, const float* w,
                            float* y, Arena& scratch) {
    check_shape(s);
    deform_conv2d_impl<simd::Vec>(s, x, offset, w, y, scratch);
}

void deform_conv2d_nchw_f32_scalar(const DeformConv2dShape& s, const float* x, const float* offset,
                                   const float* w, float* y, Arena& scratch) {
    check_shape(s);
    deform_conv2d_impl<simd::VecScalar>(s, x, offset, w, y, scratch);
}

void deform_conv2d_nchw_f32_ref(const DeformConv2dShape& s, const float* x, const float* offset, const float* w,
                                float* y) {
    const int H = s.h, W = s.w, OH = s.oh(), OW = s.ow(), KK = s.kh * s.kw;
    const int cpg = s.cin / s.groups, opg = s.cout / s.groups;
    const int64_t npix = (int64_t)OH * OW;
    for (int n = 0; n < s.n; ++n)
        for (int co = 0; co < s.cout; ++co)
            for (int oh = 0; oh < OH; ++oh)
                for (int ow = 0; ow < OW; ++ow) {
                    const int64_t pix = (int64_t)oh * OW + ow;
                    double acc = 0;
                    for (int c = 0; c < cpg; ++c) {
                        const int ci = (co / opg) * cpg + c;
                        const float* xc = x + ((int64_t)n * s.cin + ci) * H * W;
                        for (int i = 0; i < s.kh; ++i)
                            for (int j = 0; j < s.kw; ++j) {
                                const int k = i * s.kw + j;
                                const float* off = offset + (int64_t)n * 2 * KK * npix;
                                const float yy = (float)(oh * s.sh - s.ph + i * s.dh) + off[(2 * k) * npix + pix];
                                const float xx = (float)(ow * s.sw - s.pw + j * s.dw) + off[(2 * k + 1) * npix + pix];
                                float v = 0.f;
                                if (yy > -1.f && xx > -1.f && yy < (float)H && xx < (float)W) {
                                    const int y0 = (int)std::floor(yy), x0 = (int)std::floor(xx);
                                    const float ly = yy - (float)y0, lx = xx - (float)x0;
                                    auto at = [&](int r, int q) {
                                        return (r >= 0 && r < H && q >= 0 && q < W) ? xc[(int64_t)r * W + q] : 0.f;
                                    };
                                    v = (1 - ly) * (1 - lx) * at(y0, x0) + (1 - ly) * lx * at(y0, x0 + 1) +
                                        ly * (1 - lx) * at(y0 + 1, x0) + ly * lx * at(y0 + 1, x0 + 1);
                                }
                                acc += (double)w[(((int64_t)co * cpg + c) * s.kh + i) * s.kw + j] * (double)v;
                            }
                    }
                    y[((int64_t)n * s.cout + co) * npix + pix] = (float)acc;
                }
}

}  // namespace p3d
