#pragma once
#include <string>

#include "engine/ctx.h"
#include "layers/conv.h"
#include "weights_io/weight_store.h"

namespace p3d {

// mmcv DeformConv2dPack (DCNv1): conv_offset 3x3 (bias) -> 18 offsets -> deformable 3x3 conv
// (groups, no bias, no BN after it).
struct DeformConv2d {
    int c = 0, groups = 1;
    Conv2d offset;  // [18, c, 3, 3] + bias
    Tensor weight;  // [c, c / groups, 3, 3]
    void load(WeightStore& ws, const std::string& prefix, int c, int groups);
    // x [N, c, H, W] -> [N, c, H, W]
    Tensor forward(const Tensor& x, Ctx& ctx) const;
};

}  // namespace p3d
