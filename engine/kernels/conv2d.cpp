// Baseline convolution: the naive loop, threaded over (n, co). The fast-kernel work replaces
// conv2d_nchw_f32's internals (implicit GEMM, 1x1 path, Winograd) behind the same signature.
#include "engine/kernels/conv2d.h"

#include <cstring>

#include "engine/parallel.h"

namespace p3d {

PackedConv conv2d_pack(const Conv2dGeom& g, const float* w) {
    PackedConv p;
    p.g = g;
    p.w = Tensor::empty({g.cout, g.cin / g.groups, g.kh, g.kw});
    std::memcpy(p.w.data(), w, sizeof(float) * p.w.numel());
    return p;
}

static void conv_one_channel(const Conv2dShape& s, const float* x, const float* w, const float* bias,
                             const float* residual, Act act, float* y, int n, int co) {
    const Conv2dGeom& g = s.g;
    const int OH = s.oh(), OW = s.ow();
    const int cpg = g.cin / g.groups, opg = g.cout / g.groups, grp = co / opg;
    float* yo = y + ((int64_t)n * g.cout + co) * OH * OW;
    for (int oh = 0; oh < OH; ++oh)
        for (int ow = 0; ow < OW; ++ow) {
            float acc = 0.f;
            for (int c = 0; c < cpg; ++c) {
                const float* xc = x + ((int64_t)n * g.cin + grp * cpg + c) * s.h * s.w;
                const float* wc = w + ((int64_t)co * cpg + c) * g.kh * g.kw;
                for (int i = 0; i < g.kh; ++i) {
                    int ih = oh * g.sh - g.ph + i * g.dh;
                    if (ih < 0 || ih >= s.h) continue;
                    for (int j = 0; j < g.kw; ++j) {
                        int iw = ow * g.sw - g.pw + j * g.dw;
                        if (iw < 0 || iw >= s.w) continue;
                        acc += wc[i * g.kw + j] * xc[(int64_t)ih * s.w + iw];
                    }
                }
            }
            int64_t o = (int64_t)oh * OW + ow;
            float v = acc + (bias ? bias[co] : 0.f);
            if (residual) v += residual[((int64_t)n * g.cout + co) * OH * OW + o];
            yo[o] = apply_act(v, act);
        }
}

void conv2d_nchw_f32(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                     const float* residual, Act act, float* y, Arena& scratch, bool exact) {
    const int64_t jobs = (int64_t)s.n * s.g.cout;
    parallel_for(jobs, [&](int64_t j) {
        conv_one_channel(s, x, w.w.data(), bias, residual, act, y, (int)(j / s.g.cout), (int)(j % s.g.cout));
    });
}

void conv2d_nchw_f32_ref(const Conv2dShape& s, const float* x, const float* w, const float* bias,
                         const float* residual, Act act, float* y) {
    for (int n = 0; n < s.n; ++n)
        for (int co = 0; co < s.g.cout; ++co) conv_one_channel(s, x, w, bias, residual, act, y, n, co);
}

}  // namespace p3d
