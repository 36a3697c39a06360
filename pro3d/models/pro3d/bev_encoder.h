#pragma once
// Pro3D's light BEV encoder (docs/pro3d.md, bev_encoder = "single_conv"): Conv3x3(context_channels
// -> bev_conv_out, no bias) + BN (folded) + ReLU at BEV resolution. Weights prefix.conv.weight
// [cout, cin, 3, 3], prefix.bn.{weight, bias, running_mean, running_var}.
#include <string>

#include "layers/conv.h"

namespace p3d {

struct SingleConvBevEncoder {
    Conv2d conv;
    void load(WeightStore& ws, const std::string& prefix, int cin, int cout);
    // bev [N, cin, Y, X] -> [N, cout, Y, X]
    Tensor forward(const Tensor& bev, Ctx& ctx) const { return conv.forward(bev, ctx); }
};

}  // namespace p3d
