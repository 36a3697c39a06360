#include "engine/kernels/conv_transpose2d.h"

#include <cstring>

#include "engine/kernels/gemm.h"
#include "engine/parallel.h"

namespace p3d {

PackedConvT conv_transpose2d_pack(const ConvT2dGeom& g, const float* w) {
    PackedConvT p;
    p.g = g;
    const int cin_g = g.cin / g.groups, cout_g = g.cout / g.groups, kk = g.kh * g.kw;
    p.w = Tensor::empty({g.cin, cout_g, g.kh, g.kw});
    std::memcpy(p.w.data(), w, sizeof(float) * (size_t)p.w.numel());
    p.wt = Tensor::empty({g.groups, (int64_t)cout_g * kk, cin_g});
    float* d = p.wt.data();
    for (int grp = 0; grp < g.groups; ++grp)
        for (int ci = 0; ci < cin_g; ++ci)
            for (int r = 0; r < cout_g * kk; ++r)  // r = co_l*kk + i*kw + j
                d[((int64_t)grp * cout_g * kk + r) * cin_g + ci] = w[((int64_t)grp * cin_g + ci) * cout_g * kk + r];
    return p;
}

bool conv_transpose2d_is_k_eq_s(const ConvT2dGeom& g) {
    return g.kh == g.sh && g.kw == g.sw && g.ph == 0 && g.pw == 0 && g.dh == 1 && g.dw == 1;
}

static inline float relu_keep_nan(float v) { return (v > 0.f || v != v) ? v : 0.f; }

// Output channel plane co (local co_l of its group) from the GEMM columns cols [cout_g*kk, H*W].
static void col2im_plane(const ConvT2dShape& s, const float* cols, int co_l, float b, Act act, float* yp) {
    const ConvT2dGeom& g = s.g;
    const int OH = s.oh(), OW = s.ow(), H = s.h, W = s.w, kk = g.kh * g.kw;
    const int64_t hw = (int64_t)H * W;
    if (conv_transpose2d_is_k_eq_s(g)) {
        // Every output pixel gets at most one tap: (oh, ow) = (ih*kh + i, iw*kw + j).
        // Rows/cols past H*kh (output_padding) get the bias only.
        for (int64_t p = 0; p < (int64_t)OH * OW; ++p) yp[p] = b;
        for (int i = 0; i < g.kh; ++i)
            for (int j = 0; j < g.kw; ++j) {
                const float* c = cols + ((int64_t)co_l * kk + i * g.kw + j) * hw;
                for (int ih = 0; ih < H; ++ih) {
                    float* yr = yp + (int64_t)(ih * g.kh + i) * OW + j;
                    const float* cr = c + (int64_t)ih * W;
                    for (int iw = 0; iw < W; ++iw) yr[(int64_t)iw * g.kw] += cr[iw];
                }
            }
    } else {
        for (int64_t p = 0; p < (int64_t)OH * OW; ++p) yp[p] = b;
        for (int i = 0; i < g.kh; ++i)
            for (int j = 0; j < g.kw; ++j) {
                const float* c = cols + ((int64_t)co_l * kk + i * g.kw + j) * hw;
                for (int ih = 0; ih < H; ++ih) {
                    const int oh = ih * g.sh - g.ph + i * g.dh;
                    if (oh < 0 || oh >= OH) continue;
                    float* yr = yp + (int64_t)oh * OW;
                    const float* cr = c + (int64_t)ih * W;
                    for (int iw = 0; iw < W; ++iw) {
                        const int ow = iw * g.sw - g.pw + j * g.dw;
                        if (ow >= 0 && ow < OW) yr[ow] += cr[iw];
                    }
                }
            }
    }
    if (act == Act::relu)
        for (int64_t p = 0; p < (int64_t)OH * OW; ++p) yp[p] = relu_keep_nan(yp[p]);
}

void conv_transpose2d_nchw_f32(const ConvT2dShape& s, const float* x, const PackedConvT& w, const float* bias, Act act,
                               float* y, Arena& scratch) {
    const ConvT2dGeom& g = s.g;
    const int cin_g = g.cin / g.groups, cout_g = g.cout / g.groups, kk = g.kh * g.kw;
    const int64_t hw = (int64_t)s.h * s.w, ohw = (int64_t)s.oh() * s.ow(), M = (int64_t)cout_g * kk;
    // All groups' columns at once ([groups][M][H*W] = cout*kh*kw*H*W floats), so col2im runs one
    // parallel loop over every output channel (depthwise deconvs have one channel per group).
    Tensor cols = scratch.alloc({(int64_t)g.groups * M, hw});
    for (int n = 0; n < s.n; ++n) {
        for (int grp = 0; grp < g.groups; ++grp) {
            const float* xg = x + ((int64_t)n * g.cin + (int64_t)grp * cin_g) * hw;
            gemm_f32(M, hw, cin_g, w.wt.data() + (int64_t)grp * M * cin_g, cin_g, false, xg, hw, false, 0.f,
                     cols.data() + (int64_t)grp * M * hw, hw);
        }
        parallel_for(g.cout, [&](int64_t co) {
            const int grp = (int)co / cout_g, co_l = (int)co % cout_g;
            col2im_plane(s, cols.data() + (int64_t)grp * M * hw, co_l, bias ? bias[co] : 0.f, act,
                         y + ((int64_t)n * g.cout + co) * ohw);
        });
    }
}

void conv_transpose2d_nchw_f32_ref(const ConvT2dShape& s, const float* x, const float* w, const float* bias, Act act,
                                   float* y) {
    const ConvT2dGeom& g = s.g;
    const int cin_g = g.cin / g.groups, cout_g = g.cout / g.groups, OH = s.oh(), OW = s.ow();
    for (int n = 0; n < s.n; ++n)
        for (int co = 0; co < g.cout; ++co) {
            const int grp = co / cout_g, co_l = co % cout_g;
            for (int oh = 0; oh < OH; ++oh)
                for (int ow = 0; ow < OW; ++ow) {
                    double acc = bias ? bias[co] : 0.0;
                    for (int c = 0; c < cin_g; ++c) {
                        const int ci = grp * cin_g + c;
                        for (int i = 0; i < g.kh; ++i) {
                            const int t = oh + g.ph - i * g.dh;  // = ih * sh
                            if (t < 0 || t % g.sh) continue;
                            const int ih = t / g.sh;
                            if (ih >= s.h) continue;
                            for (int j = 0; j < g.kw; ++j) {
                                const int u = ow + g.pw - j * g.dw;
                                if (u < 0 || u % g.sw) continue;
                                const int iw = u / g.sw;
                                if (iw >= s.w) continue;
                                acc += (double)x[(((int64_t)n * g.cin + ci) * s.h + ih) * s.w + iw] *
                                       w[(((int64_t)ci * cout_g + co_l) * g.kh + i) * g.kw + j];
                            }
                        }
                    }
                    float v = (float)acc;
                    if (act == Act::relu && !(v > 0.f) && v == v) v = 0.f;
                    y[(((int64_t)n * g.cout + co) * OH + oh) * OW + ow] = v;
                }
        }
}

}  // namespace p3d
