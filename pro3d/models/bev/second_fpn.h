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

// Pixel shuffle: y[n, c0 + co, oh*s + i, ow*s + j] = t[n, (co*s + i)*s + j, oh, ow]
void pixel_shuffle_into_nchw_f32(const float* t, int n, int cout, int s, int h, int w, float* y, int ytotal, int c0);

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
