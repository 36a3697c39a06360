#pragma once
// mmdet3d SECONDFPN (docs/bevheight.md, graph): one deblock per input level = (Conv2d k=s=1/x for x < 1 |
// ConvTranspose2d k=s=x for x >= 1, no bias) -> BN (eps 1e-3) -> ReLU; outputs concatenated on
// channels in level order. Weights: `prefix.deblocks.{i}.0.weight` ([out, in, k, k] for the conv,
// [in, out, k, k] for the deconv) and BN `prefix.deblocks.{i}.1.*`.
#include <string>
#include <vector>

#include "engine/ctx.h"
#include "engine/kernels/conv2d.h"
#include "layers/conv.h"
#include "layers/deconv_ks.h"

namespace p3d {

struct SecondFpn {
    struct Level {
        bool up = false;  // deconv (stride >= 1) or strided conv
        int k = 1;
        Conv2d conv;      // the down levels (BN + ReLU fused)
        DeconvKS deconv;  // the up levels
    };
    std::vector<Level> levels;
    int out = 0;  // channels per level

    // in_channels and strides per level; out = channels of each deblock.
    void load(WeightStore& ws, const std::string& prefix, const std::vector<int>& in_channels,
              const std::vector<double>& strides, int out);
    // xs[i] [N, in_i, H_i, W_i] (every level must reach the same size) -> [N, levels*out, H', W']
    Tensor forward(const Tensor* xs, int n_levels, Ctx& ctx) const;
    // The same, one level at a time (so a level's input can die as soon as it is consumed):
    // alloc_output from level 0's input, then forward_level for every level i.
    Tensor alloc_output(const Tensor& x0, Ctx& ctx) const;
    void forward_level(int i, const Tensor& xi, Tensor& y, Ctx& ctx) const;
};

}  // namespace p3d
