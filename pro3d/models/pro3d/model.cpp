#include "pro3d/models/pro3d/model.h"

#include <cstring>

#include "layers/two_way.h"
#include "pro3d/models/bev/lss.h"
#include "pro3d/models/bev/scene_prior.h"
#include "pro3d/models/pro3d/bev_encoder.h"
#include "pro3d/models/pro3d/prompt_encoder.h"

namespace p3d {

struct Pro3DModelImpl {
    Pro3DConfig cfg;
    ImageEncoder img;
    PromptEncoder prompt;
    TwoWayBlock fusion;
    LiftPool lift;
    SingleConvBevEncoder bev_conv;  // single_conv: head.bev_encoder
    BevTrunkNeck trunk;  // resnet_fpn
    CenterHead head;
    Tensor image_pe;         // the dense PE [1, N, d] (constant per config: computed at load)
    std::vector<int> group;  // prompt class -> head label
};

Pro3DModel::Pro3DModel() : impl_(std::make_unique<Pro3DModelImpl>()) {}
Pro3DModel::~Pro3DModel() = default;
Pro3DModel::Pro3DModel(Pro3DModel&&) noexcept = default;
Pro3DModel& Pro3DModel::operator=(Pro3DModel&&) noexcept = default;

const Pro3DConfig& Pro3DModel::config() const { return impl_->cfg; }

void Pro3DModel::load(WeightStore& ws, const Pro3DConfig& c) {
    Pro3DModelImpl& m = *impl_;
    m.cfg = c;
    const BevHeightConfig& b = c.bev;
    m.img.load(ws, b, c.img_in_channels());
    m.prompt.load(ws, "prompt_encoder", c.d(), c.num_classes(), b.final_h, b.final_w, c.prompt_pe,
                  c.prompt_half_pixel, c.class_token);
    m.fusion.load(ws, "fusion", c.d(), c.fusion_heads, c.fusion_mlp, c.fusion_downsample);
    m.lift.load(ws, b);
    int head_in = 0;
    if (c.bev_encoder == BevEncoderKind::single_conv) {
        m.bev_conv.load(ws, "head.bev_encoder", b.context_channels, c.bev_conv_out);
        head_in = c.bev_conv_out;
    } else {
        m.trunk.load(ws, b);
        head_in = m.trunk.out_channels;
    }
    load_center_head(m.head, ws, b, head_in);
    m.group = c.group_labels();
    Ctx tmp;
    Tensor pe = m.prompt.dense_tokens(b.feat_h(), b.feat_w(), tmp);
    m.image_pe = Tensor::empty(pe.shape());
    m.image_pe.copy_from(pe);
}

void Pro3DModel::load(WeightStore& ws) {
    const std::string& graph = ws.file().meta("graph");
    if (graph != "pro3d") throw_input(ws.file().path(), ": metadata 'graph' is '", graph, "', expected 'pro3d'");
    load(ws, Pro3DConfig::from_json(ws.config(), ws.file().path()));
    ws.check_all_used();
}

Tensor Pro3DModel::image_input(const Tensor& frame, const Tensor* prior, Ctx& ctx) const {
    const Pro3DConfig& c = impl_->cfg;
    return frame_with_prior(frame, prior, c.use_prior, c.bev.final_h, c.bev.final_w, ctx, "Pro3D");
}

Tensor Pro3DModel::forward_image(const Tensor& img, Ctx& ctx, Pro3DTaps* taps) const {
    const Pro3DModelImpl& m = *impl_;
    m.img.check_input(img, "Pro3D");
    P3D_CHECK(img.dim(0) == 1, "Pro3D runs one frame, got a batch of ", img.dim(0));
    Tensor neck = m.img.forward(img, ctx, taps ? &taps->bev.img_feats : nullptr);
    if (taps) taps->bev.img_neck = neck;
    return nchw_to_tokens(neck, ctx);
}

void Pro3DModel::forward_3d(Tensor fused, const Tensor& cam_vec, const FrustumPlan& plan, Ctx& ctx,
                            BevHeadOutputs& out, Pro3DTaps* taps) const {
    const Pro3DModelImpl& m = *impl_;
    check_plan(plan, m.cfg.bev);
    for (TaskHeadOutputs& t : out.tasks) t = TaskHeadOutputs{};
    BevHeightTaps* bt = taps ? &taps->bev : nullptr;
    Tensor bev = m.lift.forward(std::move(fused), cam_vec, plan, ctx, bt);
    Tensor enc;
    if (m.cfg.bev_encoder == BevEncoderKind::single_conv) {
        auto t = ctx.prof.scope("pro3d.bev_encoder");
        enc = m.bev_conv.forward(bev, ctx);
        if (taps) taps->bev_enc = enc;
    } else {
        enc = m.trunk.forward(bev, ctx, bt);
    }
    bev = Tensor();
    run_center_head(m.head, std::move(enc), ctx, out, bt);
}

namespace {

struct FrameSide {
    TwoWayBlock::ImageSide side;
    Tensor tokens;  // [1, 3K, d]
};

}  // namespace

// Image stages, prompt tokens and the fusion's image side: the part both modes share.
static FrameSide frame_side(const Pro3DModel& model, const Pro3DModelImpl& m, const Tensor& img,
                            const float* boxes, const int* classes, int K, Ctx& ctx, Pro3DTaps* taps) {
    FrameSide f;
    Tensor x = model.forward_image(img, ctx, taps);
    {
        auto t = ctx.prof.scope("pro3d.fusion");
        m.fusion.prepare(x, m.image_pe, ctx, f.side);
        f.tokens = m.prompt.forward(boxes, classes, K, ctx);
    }
    if (taps) {
        const BevHeightConfig& b = m.cfg.bev;
        taps->image_pe = tokens_to_nchw(m.image_pe, b.feat_h(), b.feat_w(), ctx);
        taps->tokens = f.tokens.reshape({3 * (int64_t)K, (int64_t)m.cfg.d()});
    }
    return f;
}

static Tensor fuse(const Pro3DModelImpl& m, const TwoWayBlock::ImageSide& side, const Tensor& tokens, Ctx& ctx) {
    auto t = ctx.prof.scope("pro3d.fusion");
    Tensor y = m.fusion.forward(side, tokens, ctx);
    return tokens_to_nchw(y, m.cfg.bev.feat_h(), m.cfg.bev.feat_w(), ctx);
}

void Pro3DModel::forward(const Tensor& img, const Tensor& cam_vec, const FrustumPlan& plan, const float* boxes,
                         const int* classes, int K, Ctx& ctx, BevHeadOutputs& out, Pro3DTaps* taps) const {
    const Pro3DModelImpl& m = *impl_;
    check_plan(plan, m.cfg.bev);
    P3D_CHECK(K >= 0, "Pro3D: ", K, " prompts");
    for (TaskHeadOutputs& t : out.tasks) t = TaskHeadOutputs{};
    if (K == 0) {  // a prompted detector has nothing to lift
        out.tasks.clear();
        out.num_tasks = 0;
        return;
    }
    Tensor fused;
    {
        FrameSide f = frame_side(*this, m, img, boxes, classes, K, ctx, taps);
        fused = fuse(m, f.side, f.tokens, ctx);
    }
    if (taps) taps->fused = fused;
    forward_3d(std::move(fused), cam_vec, plan, ctx, out, taps);
}

void Pro3DModel::forward_per_prompt(const Tensor& img, const Tensor& cam_vec, const FrustumPlan& plan,
                                    const float* boxes, const int* classes, int K, Ctx& ctx, BoxDecoder& decoder,
                                    std::vector<Pro3DPromptBox>& kept, std::vector<Pro3DPass>* passes,
                                    bool want_taps, Pro3DTaps* frame_taps, Pro3DPass* work) const {
    const Pro3DModelImpl& m = *impl_;
    check_plan(plan, m.cfg.bev);
    P3D_CHECK(K >= 0, "Pro3D: ", K, " prompts");
    kept.clear();
    if (passes) passes->resize(K);
    if (K == 0) return;
    FrameSide f = frame_side(*this, m, img, boxes, classes, K, ctx, frame_taps);
    const int64_t d = m.cfg.d();
    Tensor per = f.tokens.reshape({(int64_t)K, 3, d});
    Pro3DPass local;
    Pro3DPass& w = work ? *work : local;
    for (int p = 0; p < K; ++p) {
        Pro3DTaps* pt = passes && want_taps ? &(*passes)[p].taps : nullptr;
        BevHeadOutputs& heads = passes ? (*passes)[p].heads : w.heads;
        std::vector<Box3D>& dec = passes ? (*passes)[p].boxes : w.boxes;
        Tensor fused = fuse(m, f.side, per.index0(p).reshape({1, 3, d}), ctx);
        if (pt) pt->fused = fused;
        forward_3d(std::move(fused), cam_vec, plan, ctx, heads, pt);
        {
            auto t = ctx.prof.scope("pro3d.decode");
            decoder.decode(heads.tasks, 0, dec);
        }
        const int label = m.group[classes[p]];
        int best = -1;
        for (size_t i = 0; i < dec.size(); ++i)
            if (dec[i].label == label && (best < 0 || dec[i].score > dec[best].score)) best = (int)i;
        if (best >= 0) kept.push_back({dec[best], p});
    }
}

}  // namespace p3d
