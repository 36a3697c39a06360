#pragma once
// The parts of BEVHeight's network (pro3d/models/bev/model.h) that the Pro3D graph
// (pro3d/models/pro3d/model.h) shares: the image encoder (ResNet + SECONDFPN), the lift
// (HeightNet -> height softmax -> fused lift + voxel pooling, with the LSSFPN buffers checked at
// load), BEVHeight's BEV trunk + BEV SECONDFPN, and the CenterHead. One copy of each forward walk;
// both graphs call these.
#include <array>
#include <string>

#include "engine/ctx.h"
#include "layers/resnet.h"
#include "pro3d/models/bev/bev_head.h"
#include "pro3d/models/bev/height_net.h"
#include "pro3d/models/bev/model.h"
#include "pro3d/models/bev/second_fpn.h"

namespace p3d {

// backbone.img_backbone (ResNet, stem with in_channels) + backbone.img_neck (SECONDFPN).
struct ImageEncoder {
    int in_channels = 3, final_h = 0, final_w = 0;
    ResNet img;
    SecondFpn neck;
    void load(WeightStore& ws, const BevHeightConfig& c, int in_channels);
    void check_input(const Tensor& x, const char* graph) const;
    std::array<Tensor, 4> forward_backbone(const Tensor& x, Ctx& ctx) const;  // C2..C5 (profiled)
    Tensor forward_neck(const std::array<Tensor, 4>& feats, Ctx& ctx) const;
    // x [B, in_channels, final_h, final_w] -> [B, 4*img_neck_out, fH, fW]. With `feats` the
    // per-stage path (C2..C5 kept as taps); without, each neck level runs as soon as its stage
    // exists (C2..C4 die early). Both give the same bits (tests/test_bev_model.cpp).
    Tensor forward(const Tensor& x, Ctx& ctx, std::array<Tensor, 4>* feats) const;
};

// backbone.height_net + the four LSSFPN buffers (checked against the config at load).
struct LiftPool {
    HeightNet height_net;
    void load(WeightStore& ws, const BevHeightConfig& c);
    // x [B, in, fH, fW] (moved in: dies after the HeightNet) -> BEV [B, context_channels, Y, X].
    // Fills taps->height_logits, context, height_prob, bev when taps is given.
    Tensor forward(Tensor x, const Tensor& cam_vec, const FrustumPlan& plan, Ctx& ctx, BevHeightTaps* taps) const;
};
// The plan must be the config's frustum -> voxel table.
void check_plan(const FrustumPlan& plan, const BevHeightConfig& c);

// head.trunk + head.neck: BEVHeight's BEV ResNet trunk and BEV SECONDFPN.
struct BevTrunkNeck {
    BevTrunk trunk;
    SecondFpn neck;
    int out_channels = 0;  // levels * bev_neck_out (the CenterHead's input)
    void load(WeightStore& ws, const BevHeightConfig& c);
    // bev [B, context_channels, Y, X] -> [B, out_channels, Y', X']; taps->trunk, bev_neck.
    Tensor forward(const Tensor& bev, Ctx& ctx, BevHeightTaps* taps) const;
};

// head.shared_conv + head.task_heads.{t} for the config's tasks, on an input of `in` channels.
void load_center_head(CenterHead& head, WeightStore& ws, const BevHeightConfig& c, int in);
// x moved in -> out (profiled as bev.head); taps->shared.
void run_center_head(const CenterHead& head, Tensor x, Ctx& ctx, BevHeadOutputs& out, BevHeightTaps* taps);

}  // namespace p3d
