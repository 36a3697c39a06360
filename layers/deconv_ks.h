#pragma once
#include <string>

#include "engine/ctx.h"
#include "engine/kernels/conv2d.h"
#include "layers/conv.h"
#include "weights_io/weight_store.h"

namespace p3d {

// ConvTranspose2d with kernel == stride (no overlap), BN and ReLU folded, computed as a 1x1 conv
// to cout*s*s channels (the conv kernel's fast 1x1 path) followed by a pixel shuffle:
//   y[co, oh*s + i, ow*s + j] = relu(scale[co] * sum_ci w[ci, co, i, j] x[ci, oh, ow] + shift[co])
struct DeconvKS {
    int cin = 0, cout = 0, s = 1;
    PackedConv w;   // 1x1 conv [cout*s*s, cin, 1, 1], row (co*s + i)*s + j, BN scale folded
    Tensor bias;    // [cout*s*s] BN shift per row
    void load(WeightStore& ws, const std::string& prefix, int cin, int cout, int s, const BnSpec& bn);
    // x [N, cin, H, W] -> written into y [N, ytotal, H*s, W*s] at channel offset c0.
    void forward_into(const Tensor& x, Tensor& y, int c0, Ctx& ctx) const;
};

}  // namespace p3d
