#pragma once
// BEVHeight network (docs/bevheight.md, "The graph as implemented"): image ResNet +
// SECONDFPN -> HeightNet (camera-aware MLP/SE, 3 BasicBlocks, ASPP, DCNv1) -> height softmax ->
// fused lift + voxel pooling (pro3d/models/bev/voxel_pool.h, the geometry half) -> BEV ResNet-18-like
// trunk -> BEV SECONDFPN -> CenterHead task heads. Decoding of the head outputs lives in the
// geometry half (pro3d/models/bev/decode.h).
//
// The weights file is the one written by reference/export.py --ckpt: tensors under the released
// checkpoint's names without the Lightning prefix "model." (backbone.img_backbone.conv1.weight,
// ..., head.task_heads.5.heatmap.1.bias, the four buffers backbone.voxel_size / voxel_coord /
// voxel_num / frustum), metadata graph = "bevheight", config = BevHeightConfig as JSON.
#include <array>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/ctx.h"
#include "engine/tensor.h"
#include "pro3d/models/bev/decode.h"
#include "pro3d/models/bev/geometry.h"
#include "pro3d/models/bev/voxel_pool.h"
#include "weights_io/weight_store.h"

namespace p3d {

// All sizes of the graph. JSON keys = member names (flat object); missing keys keep the
// preset's value, unknown keys are an error. from_json validates every value and throws
// InputError("<where>: config key '<key>': <problem>").
struct BevHeightConfig {
    static constexpr int kMaxTasks = 16;

    // image backbone (torchvision-style ResNet, C2..C5 = widths 4w, 8w, 16w, 32w)
    int img_depth = 101;       // 18 | 34 | 50 | 101 | 152
    int img_base_width = 64;   // 64 = torchvision; smaller only for tests
    // image SECONDFPN: one deblock per level, all concatenated
    std::vector<double> img_neck_strides = {0.25, 0.5, 1, 2};  // <1: Conv2d k=s=1/x; >=1: ConvTranspose2d k=s=x
    int img_neck_out = 128;                                    // per level (concat = 4x)
    // input and frustum
    int final_h = 864, final_w = 1536;  // network input size (after ida)
    int downsample = 16;                // image-feature stride (fH = final_h / downsample)
    std::array<double, 3> x_bound = {0.0, 102.4, 0.4};   // [lo, hi, step] m
    std::array<double, 3> y_bound = {-51.2, 51.2, 0.4};
    std::array<double, 3> z_bound = {-5.0, 3.0, 8.0};
    std::array<double, 3> d_bound = {-2.0, 0.0, 90};     // [dmin, dmax, D] height bins
    // HeightNet
    int height_mid = 512;        // reduce_conv / MLP / SE / BasicBlock / ASPP / DCN width
    int context_channels = 80;   // C of the lifted feature
    int dcn_groups = 4;
    // BEV trunk (mmdet ResNet, BasicBlock, no maxpool, stem 7x7 s2)
    std::vector<int> bev_blocks = {2, 2, 2};  // blocks per stage (ResNet-18: 2,2,2 for 3 stages)
    std::vector<int> bev_strides = {1, 2, 2};
    int bev_base = 160;                       // stem + stage-1 width; stage s width = base * 2^s
    // BEV SECONDFPN over [BEV input, stage outputs]
    std::vector<double> bev_neck_strides = {1, 2, 4, 8};
    int bev_neck_out = 64;
    // CenterHead
    int share_conv = 64, head_conv = 64;
    std::vector<std::vector<std::string>> tasks = {
        {"car"}, {"truck", "construction_vehicle"}, {"bus", "trailer"}, {"barrier"},
        {"motorcycle", "bicycle"}, {"pedestrian", "traffic_cone"}};
    // Decoding (CenterPointBBoxCoder + circle NMS), read by the decoder of the geometry half.
    std::array<double, 2> pc_range_xy = {0.0, -51.2};
    std::array<double, 2> coder_voxel_size = {0.1, 0.1};
    int out_size_factor = 4;
    std::array<double, 6> post_center_range = {0.0, -61.2, -10.0, 122.4, 61.2, 10.0};
    int max_num = 500;
    double score_threshold = 0.1;
    std::vector<double> min_radius = {4, 12, 10, 1, 0.85, 0.175};  // squared m, per task
    int post_max_size = 83;
    // The paper's "BEVHeight w/ scene prior": the image stem takes the frame and the camera's
    // scene prior (preprocessed as the frame) concatenated, 6 channels, as Pro3D's. False for
    // every released checkpoint (and for a file whose config lacks the key).
    bool use_prior = false;

    // The geometry half's views of this config (frustum plan, decoder).
    BevGridConfig grid() const;
    DecodeConfig decode() const;

    // derived
    int feat_h() const { return final_h / downsample; }
    int feat_w() const { return final_w / downsample; }
    int num_bins() const { return (int)d_bound[2]; }
    int bev_x() const;  // voxel_num[0] = (x_hi - x_lo) / x_step (as the reference's LongTensor)
    int bev_y() const;
    int img_in_channels() const { return use_prior ? 6 : 3; }
    int img_channels(int level) const;  // C2..C5 width = base_width * 4 * 2^level (depth >= 50) or base * 2^level

    // Named presets: "r101_256x256" (R101, 864x1536, 256x256 BEV, range 102.4 m; the defaults
    // above) and "r50_128x128" (R50, 0.8 m cells, 128x128 BEV, coder voxel 0.2).
    static BevHeightConfig preset(const std::string& name);
    // JSON -> config. An optional key "preset" picks the base; other keys override it.
    static BevHeightConfig from_json(const nlohmann::json& j, const std::string& where);
    nlohmann::json to_json() const;
};

// One CenterHead task's raw outputs (decode.h's type), each [B, k, Y', X'] at the BEV neck's
// resolution: reg 2 (sub-cell centre offset x, y), height 1 (gravity-centre z), dim 3
// (log dx, dy, dz), rot 2 (sin, cos), vel 2, heatmap n_cls (logits, no sigmoid).
using BevTaskOutput = TaskHeadOutputs;
struct BevHeadOutputs {
    int num_tasks = 0;
    std::vector<TaskHeadOutputs> tasks;  // [num_tasks]; reused across frames by forward(..., out)
};

// Optional stage taps (goldens, debugging). Filled only when a pointer is passed to forward.
struct BevHeightTaps {
    std::array<Tensor, 4> img_feats;  // C2..C5 [B, 4w*2^l, H/4/2^l, W/4/2^l]
    Tensor img_neck;                  // [B, 4*img_neck_out, fH, fW]
    Tensor height_logits;             // [B, D, fH, fW]
    Tensor context;                   // [B, context_channels, fH, fW]
    Tensor height_prob;               // [B, D, fH, fW] softmax over bins
    Tensor bev;                       // [B, context_channels, bev_y, bev_x] after voxel pooling
    std::vector<Tensor> trunk;        // per stage [B, bev_base*2^s, ...]
    Tensor bev_neck;                  // [B, n_levels*bev_neck_out, Y', X']
    Tensor shared;                    // [B, share_conv, Y', X']
};

struct BevHeightModelImpl;

class BevHeightModel {
  public:
    BevHeightModel();
    ~BevHeightModel();
    BevHeightModel(BevHeightModel&&) noexcept;
    BevHeightModel& operator=(BevHeightModel&&) noexcept;

    // Reads every tensor of the graph with its shape checked, folds BN, packs weights, and
    // checks the four buffers agree with `cfg` (frustum values too). Does not call
    // ws.check_all_used() (the caller does, after loading everything it needs).
    void load(WeightStore& ws, const BevHeightConfig& cfg);
    // Convenience: config from the file's metadata, load, check_all_used.
    void load(WeightStore& ws);
    const BevHeightConfig& config() const;

    // The network input [B, img_in_channels, H, W] from a preprocessed frame [B, 3, H, W] and its
    // preprocessed scene prior (or null): pro3d/models/bev/scene_prior.h frame_with_prior.
    Tensor image_input(const Tensor& frame, const Tensor* prior, Ctx& ctx) const;

    // img     [B, img_in_channels, final_h, final_w] preprocessed (normalised, channel order as
    //         trained; with use_prior the frame's 3 channels then the prior's, image_input)
    // cam_vec [B, 27] the HeightNet camera vector (docs/bevheight-io.md; pro3d/models/bev/geometry.h computes it)
    // plan    the frustum -> voxel table of the camera (shared by the batch)
    // Per-frame path: writes into `out` (its vector is sized once, then reused: no allocation).
    void forward(const Tensor& img, const Tensor& cam_vec, const FrustumPlan& plan, Ctx& ctx, BevHeadOutputs& out,
                 BevHeightTaps* taps = nullptr) const;
    BevHeadOutputs forward(const Tensor& img, const Tensor& cam_vec, const FrustumPlan& plan, Ctx& ctx,
                           BevHeightTaps* taps = nullptr) const;

    // Stages, for goldens and benches (same code path as forward).
    std::array<Tensor, 4> forward_backbone(const Tensor& img, Ctx& ctx) const;  // C2..C5
    Tensor forward_img_neck(const std::array<Tensor, 4>& feats, Ctx& ctx) const;  // [B, 4*out, fH, fW]
    // x [B, in, fH, fW] -> [B, D + C, fH, fW] (logits then context, like the reference)
    Tensor forward_height_net(const Tensor& x, const Tensor& cam_vec, Ctx& ctx) const;
    // BEV [B, C, Y, X] -> head outputs (trunk, neck, shared conv, task heads)
    void forward_bev(const Tensor& bev, Ctx& ctx, BevHeadOutputs& out, BevHeightTaps* taps = nullptr) const;

  private:
    std::unique_ptr<BevHeightModelImpl> impl_;
};

}  // namespace p3d
