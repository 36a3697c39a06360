#pragma once
// BEVHeightHead (docs/bevheight.md, graph; weights under `head.`): BEV ResNet trunk (mmdet ResNet with
// BasicBlocks, 7x7 s2 stem, no max-pool), SECONDFPN over [BEV input, stage outputs], and the
// CenterHead: shared 3x3 conv + per task SeparateHead branches reg/height/dim/rot/vel/heatmap,
// each ConvModule 3x3 (BN, ReLU) -> Conv2d 3x3 (bias).
#include <array>
#include <string>
#include <vector>

#include "engine/ctx.h"
#include "layers/conv.h"
#include "layers/resnet.h"
#include "pro3d/models/bev/decode.h"
#include "pro3d/models/bev/second_fpn.h"

namespace p3d {

struct BevTrunk {
    Conv2d stem;                                // conv1 7x7 s2 p3 + bn1 + ReLU: [base, cin, 7, 7]
    std::vector<std::vector<BasicBlock>> stages;  // layer{s+1}: width base * 2^s
    void load(WeightStore& ws, const std::string& prefix, int cin, int base, const std::vector<int>& blocks,
              const std::vector<int>& strides);
    // x [N, cin, Y, X] -> outs[s] for every stage
    void forward(const Tensor& x, Ctx& ctx, Tensor* outs) const;
};

struct CenterHead {
    static constexpr int kBranches = 6;  // reg, height, dim, rot, vel, heatmap
    static const char* const kBranchNames[kBranches];
    struct Task {
        int n_cls = 0;
        // {branch}.0 of every branch: ConvModule [head_conv, share, 3, 3] + BN + ReLU, stacked
        // into one conv (same input): output channels [b*head_conv, (b+1)*head_conv) = branch b
        Conv2d mid;
        Conv2d out[kBranches];  // {branch}.1: [k, head_conv, 3, 3] + bias
    };
    int head_conv = 0;
    Conv2d shared;  // shared_conv: [share, in, 3, 3] + BN + ReLU
    std::vector<Task> tasks;
    void load(WeightStore& ws, const std::string& prefix, int in, int share, int head_conv,
              const std::vector<int>& task_classes);
    // x [N, in, Y', X'] -> per task outputs [N, k, Y', X'] into out (sized to tasks.size()).
    // x by value: moved in, it dies after the shared conv (the BEV neck output is large).
    void forward(Tensor x, Ctx& ctx, std::vector<TaskHeadOutputs>& out, Tensor* shared_tap) const;
};

}  // namespace p3d
