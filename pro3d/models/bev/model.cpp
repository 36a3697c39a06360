#include "pro3d/models/bev/model.h"

#include <chrono>
#include <cmath>
#include <cstring>

#include "layers/resnet.h"
#include "pro3d/models/bev/bev_head.h"
#include "engine/kernels/channel_ops.h"
#include "pro3d/models/bev/height_net.h"
#include "pro3d/models/bev/second_fpn.h"

namespace p3d {

struct BevHeightModelImpl {
    BevHeightConfig cfg;
    ResNet img;
    SecondFpn img_neck;
    HeightNet height_net;
    BevTrunk trunk;
    SecondFpn bev_neck;
    CenterHead head;
};

BevHeightModel::BevHeightModel() : impl_(std::make_unique<BevHeightModelImpl>()) {}
BevHeightModel::~BevHeightModel() = default;
BevHeightModel::BevHeightModel(BevHeightModel&&) noexcept = default;
BevHeightModel& BevHeightModel::operator=(BevHeightModel&&) noexcept = default;

const BevHeightConfig& BevHeightModel::config() const { return impl_->cfg; }

namespace {

// The four persistent LSSFPN buffers must describe the same grid and frustum as the config.
void check_buffers(WeightStore& ws, const BevHeightConfig& c) {
    const std::string& path = ws.file().path();
    const std::array<double, 3>* b[3] = {&c.x_bound, &c.y_bound, &c.z_bound};
    Tensor vs = ws.get("backbone.voxel_size", {3}), vc = ws.get("backbone.voxel_coord", {3});
    std::vector<int64_t> vn = ws.get_i64("backbone.voxel_num", {3});
    const int64_t want_n[3] = {c.bev_x(), c.bev_y(), (int64_t)((c.z_bound[1] - c.z_bound[0]) / c.z_bound[2])};
    for (int i = 0; i < 3; ++i) {
        const float s = (float)(*b[i])[2], o = (float)((*b[i])[0] + (*b[i])[2] / 2.0);
        if (vs.data()[i] != s)
            throw_input(path, ": tensor 'backbone.voxel_size': [", i, "] = ", vs.data()[i], ", the config gives ", s);
        if (std::fabs(vc.data()[i] - o) > 1e-6f * (1.f + std::fabs(o)))
            throw_input(path, ": tensor 'backbone.voxel_coord': [", i, "] = ", vc.data()[i], ", the config gives ", o);
        if (vn[i] != want_n[i])
            throw_input(path, ": tensor 'backbone.voxel_num': [", i, "] = ", vn[i], ", the config gives ", want_n[i]);
    }
    const BevGridConfig g = c.grid();
    Tensor want = create_frustum(g);
    Tensor fr = ws.get("backbone.frustum", want.shape());
    for (int64_t i = 0; i < want.numel(); ++i) {
        const float a = fr.data()[i], e = want.data()[i];
        if (!(std::fabs(a - e) <= 1e-6f + 1e-6f * std::fabs(e)))
            throw_input(path, ": tensor 'backbone.frustum': element ", i, " = ", a, ", the config's frustum has ", e);
    }
}

}  // namespace

void BevHeightModel::load(WeightStore& ws, const BevHeightConfig& c) {
    BevHeightModelImpl& m = *impl_;
    m.cfg = c;
    ResNetConfig rc;
    rc.depth = c.img_depth;
    rc.base_width = c.img_base_width;
    m.img.load(ws, "backbone.img_backbone", rc);
    std::vector<int> chans;
    for (int l = 0; l < 4; ++l) chans.push_back(c.img_channels(l));
    m.img_neck.load(ws, "backbone.img_neck", chans, c.img_neck_strides, c.img_neck_out);
    m.height_net.load(ws, "backbone.height_net", 4 * c.img_neck_out, c.height_mid, c.context_channels, c.num_bins(),
                      c.dcn_groups);
    check_buffers(ws, c);
    m.trunk.load(ws, "head.trunk", c.context_channels, c.bev_base, c.bev_blocks, c.bev_strides);
    std::vector<int> bchans = {c.context_channels};
    for (size_t s = 0; s < c.bev_blocks.size(); ++s) bchans.push_back(c.bev_base << s);
    m.bev_neck.load(ws, "head.neck", bchans, c.bev_neck_strides, c.bev_neck_out);
    std::vector<int> ncls;
    for (const auto& t : c.tasks) ncls.push_back((int)t.size());
    m.head.load(ws, "head", c.bev_neck_out * (int)bchans.size(), c.share_conv, c.head_conv, ncls);
}

void BevHeightModel::load(WeightStore& ws) {
    const std::string& graph = ws.file().meta("graph");
    if (graph != "bevheight")
        throw_input(ws.file().path(), ": metadata 'graph' is '", graph, "', expected 'bevheight'");
    load(ws, BevHeightConfig::from_json(ws.config(), ws.file().path()));
    ws.check_all_used();
}

std::array<Tensor, 4> BevHeightModel::forward_backbone(const Tensor& img, Ctx& ctx) const {
    const BevHeightConfig& c = impl_->cfg;
    P3D_CHECK(img.ndim() == 4 && img.dim(1) == 3 && img.dim(2) == c.final_h && img.dim(3) == c.final_w,
              "BEVHeight expects an image [B, 3, ", c.final_h, ", ", c.final_w, "], got ", img.shape().to_string());
    auto t = ctx.prof.scope("bev.img_backbone");
    return impl_->img.forward(img, ctx);
}

Tensor BevHeightModel::forward_img_neck(const std::array<Tensor, 4>& feats, Ctx& ctx) const {
    auto t = ctx.prof.scope("bev.img_neck");
    return impl_->img_neck.forward(feats.data(), 4, ctx);
}

Tensor BevHeightModel::forward_height_net(const Tensor& x, const Tensor& cam_vec, Ctx& ctx) const {
    Tensor logits, context;
    {
        auto t = ctx.prof.scope("bev.height_net");
        impl_->height_net.forward(x, cam_vec, ctx, logits, context);
    }
    const int64_t n = x.dim(0), hw = x.dim(2) * x.dim(3), D = logits.dim(1), C = context.dim(1);
    Tensor out = ctx.arena.alloc({n, D + C, x.dim(2), x.dim(3)});
    for (int64_t b = 0; b < n; ++b) {
        std::memcpy(out.data() + b * (D + C) * hw, logits.data() + b * D * hw, sizeof(float) * D * hw);
        std::memcpy(out.data() + (b * (D + C) + D) * hw, context.data() + b * C * hw, sizeof(float) * C * hw);
    }
    return out;
}

void BevHeightModel::forward_bev(const Tensor& bev, Ctx& ctx, BevHeadOutputs& out, BevHeightTaps* taps) const {
    const BevHeightModelImpl& m = *impl_;
    const BevHeightConfig& c = m.cfg;
    P3D_CHECK(bev.ndim() == 4 && bev.dim(1) == c.context_channels, "BEV trunk expects [B, ", c.context_channels,
              ", Y, X], got ", bev.shape().to_string());
    Tensor levels[1 + 8];
    P3D_CHECK(m.trunk.stages.size() <= 8, "at most 8 trunk stages");
    levels[0] = bev;
    {
        auto t = ctx.prof.scope("bev.trunk");
        m.trunk.forward(bev, ctx, levels + 1);
    }
    Tensor neck;
    {
        auto t = ctx.prof.scope("bev.bev_neck");
        neck = m.bev_neck.forward(levels, 1 + (int)m.trunk.stages.size(), ctx);
    }
    if (taps) {
        taps->trunk.assign(levels + 1, levels + 1 + m.trunk.stages.size());
        taps->bev_neck = neck;
    }
    for (auto& l : levels) l = Tensor();
    auto t = ctx.prof.scope("bev.head");
    m.head.forward(std::move(neck), ctx, out.tasks, taps ? &taps->shared : nullptr);
    out.num_tasks = (int)out.tasks.size();
}

void BevHeightModel::forward(const Tensor& img, const Tensor& cam_vec, const FrustumPlan& plan, Ctx& ctx,
                             BevHeadOutputs& out, BevHeightTaps* taps) const {
    const BevHeightConfig& c = impl_->cfg;
    P3D_CHECK(plan.D == c.num_bins() && plan.H == c.feat_h() && plan.W == c.feat_w() && plan.X == c.bev_x() &&
                  plan.Y == c.bev_y(),
              "frustum plan ", plan.D, "x", plan.H, "x", plan.W, " -> ", plan.Y, "x", plan.X,
              " does not match the model config");
    // Drop the previous frame's outputs first, so every frame sees the same tensor lifetimes
    // (and the arena's pooled blocks suffice from the second frame on).
    for (TaskHeadOutputs& t : out.tasks) t = TaskHeadOutputs{};
    Tensor neck;
    if (taps) {
        std::array<Tensor, 4> feats = forward_backbone(img, ctx);
        neck = forward_img_neck(feats, ctx);
        taps->img_feats = feats;
    } else {
        // Each neck level runs as soon as its stage exists, so C2..C4 die early (peak memory).
        P3D_CHECK(img.ndim() == 4 && img.dim(1) == 3 && img.dim(2) == c.final_h && img.dim(3) == c.final_w,
                  "BEVHeight expects an image [B, 3, ", c.final_h, ", ", c.final_w, "], got ", img.shape().to_string());
        using clk = std::chrono::steady_clock;
        const auto t0 = clk::now();
        double neck_ms = 0;
        impl_->img.forward_each(img, ctx, [&](int s, const Tensor& h) {
            const auto n0 = clk::now();
            if (s == 0) neck = impl_->img_neck.alloc_output(h, ctx);
            impl_->img_neck.forward_level(s, h, neck, ctx);
            neck_ms += std::chrono::duration<double, std::milli>(clk::now() - n0).count();
        });
        if (ctx.prof.enabled) {
            ctx.prof.add("bev.img_backbone", std::chrono::duration<double, std::milli>(clk::now() - t0).count() - neck_ms);
            ctx.prof.add("bev.img_neck", neck_ms);
        }
    }
    Tensor logits, context;
    {
        auto t = ctx.prof.scope("bev.height_net");
        impl_->height_net.forward(neck, cam_vec, ctx, logits, context);
    }
    if (taps) {
        taps->img_neck = neck;
        taps->height_logits = ctx.arena.alloc(logits.shape());
        taps->height_logits.copy_from(logits);
        taps->context = context;
    }
    neck = Tensor();
    Tensor bev;
    {
        auto t = ctx.prof.scope("bev.lift_pool");
        softmax_channels_nchw_f32(logits.data(), logits.dim(0), logits.dim(1), logits.dim(2) * logits.dim(3));
        bev = voxel_pool_fused(logits, context, plan, ctx);
    }
    if (taps) {
        taps->height_prob = logits;
        taps->bev = bev;
    }
    logits = Tensor();
    context = Tensor();
    forward_bev(bev, ctx, out, taps);
}

BevHeadOutputs BevHeightModel::forward(const Tensor& img, const Tensor& cam_vec, const FrustumPlan& plan, Ctx& ctx,
                                       BevHeightTaps* taps) const {
    BevHeadOutputs out;
    forward(img, cam_vec, plan, ctx, out, taps);
    return out;
}

}  // namespace p3d
