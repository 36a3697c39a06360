#include "pro3d/models/bev/model.h"

#include <cstring>

#include "pro3d/models/bev/lss.h"
#include "pro3d/models/bev/scene_prior.h"

namespace p3d {

struct BevHeightModelImpl {
    BevHeightConfig cfg;
    ImageEncoder img;
    LiftPool lift;
    BevTrunkNeck bev;
    CenterHead head;
};

BevHeightModel::BevHeightModel() : impl_(std::make_unique<BevHeightModelImpl>()) {}
BevHeightModel::~BevHeightModel() = default;
BevHeightModel::BevHeightModel(BevHeightModel&&) noexcept = default;
BevHeightModel& BevHeightModel::operator=(BevHeightModel&&) noexcept = default;

const BevHeightConfig& BevHeightModel::config() const { return impl_->cfg; }

void BevHeightModel::load(WeightStore& ws, const BevHeightConfig& c) {
    BevHeightModelImpl& m = *impl_;
    m.cfg = c;
    m.img.load(ws, c, c.img_in_channels());
    m.lift.load(ws, c);
    m.bev.load(ws, c);
    load_center_head(m.head, ws, c, m.bev.out_channels);
}

void BevHeightModel::load(WeightStore& ws) {
    const std::string& graph = ws.file().meta("graph");
    if (graph != "bevheight")
        throw_input(ws.file().path(), ": metadata 'graph' is '", graph, "', expected 'bevheight'");
    load(ws, BevHeightConfig::from_json(ws.config(), ws.file().path()));
    ws.check_all_used();
}

Tensor BevHeightModel::image_input(const Tensor& frame, const Tensor* prior, Ctx& ctx) const {
    const BevHeightConfig& c = impl_->cfg;
    return frame_with_prior(frame, prior, c.use_prior, c.final_h, c.final_w, ctx, "BEVHeight");
}

std::array<Tensor, 4> BevHeightModel::forward_backbone(const Tensor& img, Ctx& ctx) const {
    impl_->img.check_input(img, "BEVHeight");
    return impl_->img.forward_backbone(img, ctx);
}

Tensor BevHeightModel::forward_img_neck(const std::array<Tensor, 4>& feats, Ctx& ctx) const {
    return impl_->img.forward_neck(feats, ctx);
}

Tensor BevHeightModel::forward_height_net(const Tensor& x, const Tensor& cam_vec, Ctx& ctx) const {
    Tensor logits, context;
    {
        auto t = ctx.prof.scope("bev.height_net");
        impl_->lift.height_net.forward(x, cam_vec, ctx, logits, context);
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
    P3D_CHECK(bev.ndim() == 4 && bev.dim(1) == m.cfg.context_channels, "BEV trunk expects [B, ",
              m.cfg.context_channels, ", Y, X], got ", bev.shape().to_string());
    run_center_head(m.head, m.bev.forward(bev, ctx, taps), ctx, out, taps);
}

void BevHeightModel::forward(const Tensor& img, const Tensor& cam_vec, const FrustumPlan& plan, Ctx& ctx,
                             BevHeadOutputs& out, BevHeightTaps* taps) const {
    const BevHeightModelImpl& m = *impl_;
    check_plan(plan, m.cfg);
    m.img.check_input(img, "BEVHeight");
    // Drop the previous frame's outputs first, so every frame sees the same tensor lifetimes
    // (and the arena's pooled blocks suffice from the second frame on).
    for (TaskHeadOutputs& t : out.tasks) t = TaskHeadOutputs{};
    Tensor neck = m.img.forward(img, ctx, taps ? &taps->img_feats : nullptr);
    if (taps) taps->img_neck = neck;
    Tensor bev = m.lift.forward(std::move(neck), cam_vec, plan, ctx, taps);
    forward_bev(bev, ctx, out, taps);
}

BevHeadOutputs BevHeightModel::forward(const Tensor& img, const Tensor& cam_vec, const FrustumPlan& plan, Ctx& ctx,
                                       BevHeightTaps* taps) const {
    BevHeadOutputs out;
    forward(img, cam_vec, plan, ctx, out, taps);
    return out;
}

}  // namespace p3d
