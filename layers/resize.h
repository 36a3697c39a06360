#pragma once
// Upsample layer: F.interpolate(x, size=... | scale_factor=..., mode='nearest' | 'bilinear',
// align_corners=...) with PyTorch's output-size and index rules (engine/kernels/resize.h).
#include <utility>

#include "engine/ctx.h"

namespace p3d {

enum class UpsampleMode { nearest, bilinear };

struct Upsample {
    UpsampleMode mode = UpsampleMode::nearest;
    // Either an output size (out_h, out_w > 0) or scale factors (scale_h, scale_w > 0).
    int out_h = 0, out_w = 0;
    double scale_h = 0, scale_w = 0;
    bool align_corners = false;  // bilinear only

    // PyTorch: size as given, else floor(in * scale_factor) (computed in double).
    std::pair<int, int> out_size(int h, int w) const;
    // x [N, C, H, W] -> [N, C, OH, OW]
    Tensor forward(const Tensor& x, Ctx& ctx) const;
};

}  // namespace p3d
