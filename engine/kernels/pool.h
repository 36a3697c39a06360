#pragma once
// 2-D pooling, NCHW, float32.
//   maxpool:  y[n,c,oh,ow] = max_{i,j valid} x[n, c, oh*sh - ph + i*dh, ow*sw - pw + j*dw]
//             (padding never wins; NaN propagates, as in PyTorch)
//   adaptive avg: y[n,c,oh,ow] = mean x[n, c, h0..h1, w0..w1], h0 = floor(oh*H/OH),
//             h1 = ceil((oh+1)*H/OH) (PyTorch's adaptive windows; 1x1 = global mean)
#include <cstdint>

namespace p3d {

struct Pool2dShape {
    int n = 1, c = 0, h = 0, w = 0;
    int kh = 1, kw = 1, sh = 1, sw = 1, ph = 0, pw = 0, dh = 1, dw = 1;
    bool ceil_mode = false;
    // PyTorch's pooling_output_shape: with ceil_mode the last window must start inside the
    // input or the left padding.
    static int out_size(int in, int k, int s, int p, int d, bool ceil) {
        int64_t num = (int64_t)in + 2 * p - (int64_t)d * (k - 1) - 1 + (ceil ? s - 1 : 0);
        int64_t o = (num >= 0 ? num / s : -((-num + s - 1) / s)) + 1;
        if (ceil && (o - 1) * s >= (int64_t)in + p) --o;
        return (int)o;
    }
    int oh() const { return out_size(h, kh, sh, ph, dh, ceil_mode); }
    int ow() const { return out_size(w, kw, sw, pw, dw, ceil_mode); }
};

// Fast path (interior windows without bounds checks), threaded over (n, c) planes.
void maxpool2d_nchw_f32(const Pool2dShape& s, const float* x, float* y);
// Naive twin (test oracle).
void maxpool2d_nchw_f32_ref(const Pool2dShape& s, const float* x, float* y);

// x [planes, H, W] -> y [planes, OH, OW]; threaded over planes. Sums in double (PyTorch's 1x1
// case is a cascade-summed mean, so a more exact sum stays closer to it than a float loop).
void adaptive_avgpool2d_nchw_f32(int64_t planes, int h, int w, int oh, int ow, const float* x, float* y);
void adaptive_avgpool2d_nchw_f32_ref(int64_t planes, int h, int w, int oh, int ow, const float* x, float* y);

}  // namespace p3d
