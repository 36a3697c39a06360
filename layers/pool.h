#pragma once
// Parameter-free pooling layers (nn.MaxPool2d, nn.AdaptiveAvgPool2d).
#include "engine/ctx.h"
#include "engine/kernels/pool.h"

namespace p3d {

struct MaxPool2d {
    int kh = 1, kw = 1, sh = 1, sw = 1, ph = 0, pw = 0, dh = 1, dw = 1;
    bool ceil_mode = false;
    // Square kernel; stride defaults to the kernel size as in PyTorch (stride <= 0).
    static MaxPool2d make(int k, int stride = 0, int pad = 0, int dil = 1, bool ceil_mode = false);
    // Checks PyTorch's own constraints (k, s, d >= 1, pad <= k/2) and throws ShapeError otherwise.
    void validate() const;
    // x [N, C, H, W] -> [N, C, OH, OW]
    Tensor forward(const Tensor& x, Ctx& ctx) const;
};

struct AdaptiveAvgPool2d {
    int oh = 1, ow = 1;
    // x [N, C, H, W] -> [N, C, oh, ow]
    Tensor forward(const Tensor& x, Ctx& ctx) const;
};

}  // namespace p3d
