#pragma once
// BEVHeight HeightNet (docs/bevheight.md; weights under `backbone.height_net.`): camera-aware MLP + SE gates
// on the reduced image feature, a context branch (1x1 conv) and a height branch (3 BasicBlocks,
// ASPP, DCNv1 groups 4, 1x1 height_layer). Outputs height logits and context separately.
#include <string>

#include "engine/ctx.h"
#include "layers/conv.h"
#include "layers/deform_conv.h"
#include "layers/linear.h"
#include "layers/resnet.h"

namespace p3d {

// ASPP(mid, mid): 1x1 + three dilated 3x3 (6/12/18) + global-pool branch, concat -> 1x1 conv1 ->
// bn1 -> ReLU (dropout is identity at eval). The global-pool branch is constant over the map,
// so its share of conv1 (W5 * x5) is a per-(n, channel) constant, added through the conv's
// residual input instead of concatenating a broadcast 5th block.
struct Aspp {
    int cin = 0, mid = 0;
    Conv2d b1, b2, b3, b4;  // conv + BN + ReLU: [mid, cin, 1|3, 1|3]
    Linear gp;              // global_avg_pool.1 (+ .2 BN folded, ReLU): [mid, cin]
    Conv2d fuse;            // conv1 on the 4 spatial branches (+ bn1 folded, ReLU): [mid, 4 mid, 1, 1]
    Linear gp_fuse;         // conv1's columns of the pooled branch (bn1 scale folded, no bias): [mid, mid]
    void load(WeightStore& ws, const std::string& prefix, int cin, int mid);
    // x [N, cin, H, W] -> [N, mid, H, W]
    Tensor forward(const Tensor& x, Ctx& ctx) const;
};

struct HeightNet {
    int cin = 0, mid = 0, context = 0, bins = 0;
    Conv2d reduce;                    // reduce_conv: 3x3 (bias) + BN + ReLU, [mid, cin, 3, 3]
    Tensor cam_scale, cam_shift;      // bn (BatchNorm1d(27)) as y = x * scale + shift, [27]
    Linear ctx_fc1, ctx_fc2, h_fc1, h_fc2;      // Mlp 27 -> mid (ReLU) -> mid
    Linear ctx_se_r, ctx_se_e, h_se_r, h_se_e;  // SELayer conv_reduce (ReLU) / conv_expand, [mid, mid]
    Conv2d context_conv;              // [context, mid, 1, 1] + bias
    BasicBlock blocks[3];             // height_conv.0..2
    Aspp aspp;                        // height_conv.3
    DeformConv2d dcn;                 // height_conv.4
    Conv2d height_layer;              // [bins, mid, 1, 1] + bias

    void load(WeightStore& ws, const std::string& prefix, int cin, int mid, int context, int bins, int dcn_groups);
    // x [N, cin, H, W], cam_vec [N, 27] -> logits [N, bins, H, W], context [N, context, H, W]
    void forward(const Tensor& x, const Tensor& cam_vec, Ctx& ctx, Tensor& logits, Tensor& ctx_out) const;
};

}  // namespace p3d
