#pragma once
// ConvTranspose2d layer (+ BatchNorm folded at load, + fused activation). nn.ConvTranspose2d's
// weight is [cin, cout/groups, kh, kw].
#include <string>

#include "engine/ctx.h"
#include "engine/kernels/conv_transpose2d.h"
#include "layers/conv.h"
#include "weights_io/weight_store.h"

namespace p3d {

struct ConvTranspose2d {
    ConvT2dGeom g;
    Act act = Act::none;
    PackedConvT w;  // [cin, cout/groups, kh, kw], BN folded
    Tensor bias;    // [cout] (zeros without bias and BN)

    // Reads `prefix.weight` (and `prefix.bias` if has_bias), folds `bn` (BnSpec as for Conv2d).
    void load(WeightStore& ws, const std::string& prefix, const ConvT2dGeom& geom, bool has_bias, const BnSpec& bn = {},
              Act a = Act::none);
    // x [N, cin, H, W] -> [N, cout, OH, OW]
    Tensor forward(const Tensor& x, Ctx& ctx) const;
};

}  // namespace p3d
