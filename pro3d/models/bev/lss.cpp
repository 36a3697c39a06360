#include "pro3d/models/bev/lss.h"

#include "engine/kernels/channel_ops.h"

#include <chrono>
#include <cmath>

namespace p3d {

void ImageEncoder::load(WeightStore& ws, const BevHeightConfig& c, int in_ch) {
    in_channels = in_ch;
    final_h = c.final_h;
    final_w = c.final_w;
    ResNetConfig rc;
    rc.depth = c.img_depth;
    rc.base_width = c.img_base_width;
    rc.in_channels = in_ch;
    img.load(ws, "backbone.img_backbone", rc);
    std::vector<int> chans;
    for (int l = 0; l < 4; ++l) chans.push_back(c.img_channels(l));
    neck.load(ws, "backbone.img_neck", chans, c.img_neck_strides, c.img_neck_out);
}

void ImageEncoder::check_input(const Tensor& x, const char* graph) const {
    P3D_CHECK(x.ndim() == 4 && x.dim(1) == in_channels && x.dim(2) == final_h && x.dim(3) == final_w, graph,
              " expects an image [B, ", in_channels, ", ", final_h, ", ", final_w, "], got ", x.shape().to_string());
}

std::array<Tensor, 4> ImageEncoder::forward_backbone(const Tensor& x, Ctx& ctx) const {
    auto t = ctx.prof.scope("bev.img_backbone");
    return img.forward(x, ctx);
}

Tensor ImageEncoder::forward_neck(const std::array<Tensor, 4>& feats, Ctx& ctx) const {
    auto t = ctx.prof.scope("bev.img_neck");
    return neck.forward(feats.data(), 4, ctx);
}

Tensor ImageEncoder::forward(const Tensor& x, Ctx& ctx, std::array<Tensor, 4>* feats) const {
    if (feats) {
        *feats = forward_backbone(x, ctx);
        return forward_neck(*feats, ctx);
    }
    Tensor y;
    using clk = std::chrono::steady_clock;
    const auto t0 = clk::now();
    double neck_ms = 0;
    img.forward_each(x, ctx, [&](int s, const Tensor& h) {
        const auto n0 = clk::now();
        if (s == 0) y = neck.alloc_output(h, ctx);
        neck.forward_level(s, h, y, ctx);
        neck_ms += std::chrono::duration<double, std::milli>(clk::now() - n0).count();
    });
    if (ctx.prof.enabled) {
        ctx.prof.add("bev.img_backbone", std::chrono::duration<double, std::milli>(clk::now() - t0).count() - neck_ms);
        ctx.prof.add("bev.img_neck", neck_ms);
    }
    return y;
}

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

void LiftPool::load(WeightStore& ws, const BevHeightConfig& c) {
    height_net.load(ws, "backbone.height_net", 4 * c.img_neck_out, c.height_mid, c.context_channels, c.num_bins(),
                    c.dcn_groups);
    check_buffers(ws, c);
}

void check_plan(const FrustumPlan& plan, const BevHeightConfig& c) {
    P3D_CHECK(plan.D == c.num_bins() && plan.H == c.feat_h() && plan.W == c.feat_w() && plan.X == c.bev_x() &&
                  plan.Y == c.bev_y(),
              "frustum plan ", plan.D, "x", plan.H, "x", plan.W, " -> ", plan.Y, "x", plan.X,
              " does not match the model config");
}

Tensor LiftPool::forward(Tensor x, const Tensor& cam_vec, const FrustumPlan& plan, Ctx& ctx,
                         BevHeightTaps* taps) const {
    Tensor logits, context;
    {
        auto t = ctx.prof.scope("bev.height_net");
        height_net.forward(x, cam_vec, ctx, logits, context);
    }
    if (taps) {
        taps->height_logits = ctx.arena.alloc(logits.shape());
        taps->height_logits.copy_from(logits);
        taps->context = context;
    }
    x = Tensor();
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
    return bev;
}

void BevTrunkNeck::load(WeightStore& ws, const BevHeightConfig& c) {
    trunk.load(ws, "head.trunk", c.context_channels, c.bev_base, c.bev_blocks, c.bev_strides);
    std::vector<int> bchans = {c.context_channels};
    for (size_t s = 0; s < c.bev_blocks.size(); ++s) bchans.push_back(c.bev_base << s);
    neck.load(ws, "head.neck", bchans, c.bev_neck_strides, c.bev_neck_out);
    out_channels = c.bev_neck_out * (int)bchans.size();
}

Tensor BevTrunkNeck::forward(const Tensor& bev, Ctx& ctx, BevHeightTaps* taps) const {
    Tensor levels[1 + 8];
    P3D_CHECK(trunk.stages.size() <= 8, "at most 8 trunk stages");
    levels[0] = bev;
    {
        auto t = ctx.prof.scope("bev.trunk");
        trunk.forward(bev, ctx, levels + 1);
    }
    Tensor y;
    {
        auto t = ctx.prof.scope("bev.bev_neck");
        y = neck.forward(levels, 1 + (int)trunk.stages.size(), ctx);
    }
    if (taps) {
        taps->trunk.assign(levels + 1, levels + 1 + trunk.stages.size());
        taps->bev_neck = y;
    }
    return y;
}

void load_center_head(CenterHead& head, WeightStore& ws, const BevHeightConfig& c, int in) {
    std::vector<int> ncls;
    for (const auto& t : c.tasks) ncls.push_back((int)t.size());
    head.load(ws, "head", in, c.share_conv, c.head_conv, ncls);
}

void run_center_head(const CenterHead& head, Tensor x, Ctx& ctx, BevHeadOutputs& out, BevHeightTaps* taps) {
    auto t = ctx.prof.scope("bev.head");
    head.forward(std::move(x), ctx, out.tasks, taps ? &taps->shared : nullptr);
    out.num_tasks = (int)out.tasks.size();
}

}  // namespace p3d
