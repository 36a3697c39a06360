// Golden-graph runners for the Pro3D graph (reference: reference/p3d_ref/graphs/pro3d.py; contract
// docs/pro3d.md): prompt encoder, fusion block, BEV encoder, the whole 3D branch (both fusion
// modes) and the 2D <-> 3D link.
#include <cmath>
#include <string>

#include "engine/check.h"
#include "layers/two_way.h"
#include "pro3d/models/bev/geometry.h"
#include "pro3d/models/bev/voxel_pool.h"
#include "pro3d/models/pro3d/bev_encoder.h"
#include "pro3d/models/pro3d/link.h"
#include "pro3d/models/pro3d/model.h"
#include "pro3d/models/pro3d/prompt_encoder.h"
#include "pro3d/tools/golden/golden.h"

namespace p3d {

namespace {

using json = nlohmann::json;

const json& key(const GoldenCase& c, const char* k) {
    if (!c.config.is_object() || !c.config.contains(k)) throw_input(c.file.path(), ": config key '", k, "': missing");
    return c.config[k];
}
int key_int(const GoldenCase& c, const char* k) {
    const json& v = key(c, k);
    if (!v.is_number_integer() || v.get<int>() < 1)
        throw_input(c.file.path(), ": config key '", k, "': not a positive integer");
    return v.get<int>();
}
std::string key_str(const GoldenCase& c, const char* k) {
    const json& v = key(c, k);
    if (!v.is_string()) throw_input(c.file.path(), ": config key '", k, "': not a string");
    return v.get<std::string>();
}
PromptPe key_pe(const GoldenCase& c) {
    const std::string s = key_str(c, "prompt_pe");
    if (s != "fourier" && s != "linear") throw_input(c.file.path(), ": config key 'prompt_pe': '", s, "'");
    return s == "fourier" ? PromptPe::fourier : PromptPe::linear;
}
FusionMode key_mode(const GoldenCase& c) {
    const std::string s = key_str(c, "fusion_mode");
    if (s != "joint" && s != "per_prompt") throw_input(c.file.path(), ": config key 'fusion_mode': '", s, "'");
    return s == "joint" ? FusionMode::joint : FusionMode::per_prompt;
}

// Float class ids (the goldens store them as floats) -> integers; each must be integer-valued.
std::vector<int> class_ids(const GoldenCase& c, const Tensor& t) {
    std::vector<int> ids((size_t)t.numel());
    for (int64_t i = 0; i < t.numel(); ++i) {
        const float v = t.data()[i];
        if (v != std::round(v)) throw_input(c.file.path(), ": class id ", v, " is not an integer");
        ids[i] = (int)v;
    }
    return ids;
}

const Tensor& prompt_boxes(const GoldenCase& c, const char* name, int64_t k) {
    const Tensor& b = c.input(name);
    if (b.shape() != Shape{k, 4}) throw_input(c.file.path(), ": in/", name, " must be [", k, ", 4]");
    return b;
}

std::map<std::string, Tensor> run_prompt_encoder(GoldenCase& c, Ctx& ctx) {
    const Tensor& cls = c.input("classes");
    if (cls.ndim() != 1) throw_input(c.file.path(), ": in/classes must be [K]");
    const Tensor& boxes = prompt_boxes(c, "boxes", cls.dim(0));
    const json& hp = key(c, "prompt_half_pixel");
    if (!hp.is_boolean()) throw_input(c.file.path(), ": config key 'prompt_half_pixel': not a boolean");
    const std::string tok = key_str(c, "class_token");
    if (tok != "embed" && tok != "id") throw_input(c.file.path(), ": config key 'class_token': '", tok, "'");
    PromptEncoder pe;
    pe.load(c.ws, "prompt_encoder", key_int(c, "d"), key_int(c, "num_classes"), key_int(c, "final_h"),
            key_int(c, "final_w"), key_pe(c), hp.get<bool>(), tok == "embed" ? ClassToken::embed : ClassToken::id);
    std::vector<int> ids = class_ids(c, cls);
    Tensor t = pe.forward(boxes.data(), ids.data(), (int)ids.size(), ctx);
    return {{"tokens", t.reshape({t.dim(1), t.dim(2)})}};
}

std::map<std::string, Tensor> run_fusion(GoldenCase& c, Ctx& ctx) {
    const Tensor& img = c.input("image");
    const Tensor& tok = c.input("tokens");
    if (img.ndim() != 4 || img.dim(0) != 1) throw_input(c.file.path(), ": in/image must be [1, d, h, w]");
    const int64_t d = img.dim(1), h = img.dim(2), w = img.dim(3);
    if (tok.ndim() != 2 || tok.dim(1) != d || tok.dim(0) % 3 || tok.dim(0) == 0)
        throw_input(c.file.path(), ": in/tokens must be [3K, ", d, "]");
    PromptEncoder pe;
    pe.load_pe(c.ws, "prompt_encoder", (int)d, key_pe(c));
    TwoWayBlock fusion;
    fusion.load(c.ws, "fusion", d, key_int(c, "heads"), key_int(c, "mlp"), key_int(c, "downsample"));
    Tensor pos = pe.dense_tokens(h, w, ctx);
    TwoWayBlock::ImageSide side;
    fusion.prepare(nchw_to_tokens(img, ctx), pos, ctx, side);
    const int64_t k = tok.dim(0) / 3;
    Tensor fused;
    if (key_mode(c) == FusionMode::joint) {
        fused = tokens_to_nchw(fusion.forward(side, tok.reshape({1, 3 * k, d}), ctx), h, w, ctx);
    } else {
        fused = Tensor::empty({k, d, h, w});
        Tensor per = tok.reshape({k, 3, d});
        for (int64_t p = 0; p < k; ++p) {
            Tensor y = tokens_to_nchw(fusion.forward(side, per.index0(p).reshape({1, 3, d}), ctx), h, w, ctx);
            fused.index0(p).copy_from(y);
        }
    }
    return {{"image_pe", tokens_to_nchw(pos, h, w, ctx)}, {"fused", fused}};
}

std::map<std::string, Tensor> run_bev_encoder(GoldenCase& c, Ctx& ctx) {
    const Tensor& bev = c.input("bev");
    if (bev.ndim() != 4) throw_input(c.file.path(), ": in/bev must be [N, C, Y, X]");
    SingleConvBevEncoder enc;
    enc.load(c.ws, "head.bev_encoder", (int)bev.dim(1), key_int(c, "bev_conv_out"));
    return {{"bev_enc", enc.forward(bev, ctx)}};
}

// The stage outputs of one 3D pass under the reference's tap names, prefixed.
void put_pass(std::map<std::string, Tensor>& out, const std::string& p, const Pro3DTaps& t, const BevHeadOutputs& h,
              bool single_conv) {
    out[p + "fused"] = t.fused;
    if (single_conv) out[p + "bev_enc"] = t.bev_enc;
    put_bev_taps(out, p, t.bev, h, !single_conv);
}

// Graph pro3d: model config = golden config minus the camera and graph keys, image size from in/img.
std::map<std::string, Tensor> run_pro3d(GoldenCase& c, Ctx& ctx) {
    const Tensor& img = c.input("img");
    if (img.ndim() != 4 || img.dim(0) != 1 || img.dim(1) != 3) throw_input(c.file.path(), ": in/img must be [1, 3, H, W]");
    json mj = c.config;
    if (!mj.is_object()) throw_input(c.file.path(), ": config must be a JSON object");
    for (const char* k : {"cam_height", "cam_pitch_deg", "cam_yaw_deg", "focal", "orig_scale", "num_prompts"}) mj.erase(k);
    mj["final_h"] = img.dim(2);
    mj["final_w"] = img.dim(3);
    Pro3DModel model;
    model.load(c.ws, Pro3DConfig::from_json(mj, c.file.path()));
    const Pro3DConfig& cfg = model.config();
    const BevHeightConfig& b = cfg.bev;
    const Tensor& cam = c.input("cam_vec");
    const Tensor& geom = c.input("geom_xyz");
    if (cam.shape() != Shape{1, 27}) throw_input(c.file.path(), ": in/cam_vec must be [1, 27]");
    if (geom.shape() != Shape{b.num_bins(), b.feat_h(), b.feat_w(), 3})
        throw_input(c.file.path(), ": in/geom_xyz is ", geom.shape().to_string(), ", the config needs [", b.num_bins(),
                    ", ", b.feat_h(), ", ", b.feat_w(), ", 3]");
    const FrustumPlan plan = build_frustum_plan_from_points(geom.data(), b.num_bins(), b.feat_h(), b.feat_w(), b.grid());
    const Tensor& cls = c.input("prompt_classes");
    if (cls.ndim() != 1) throw_input(c.file.path(), ": in/prompt_classes must be [K]");
    const Tensor& boxes = prompt_boxes(c, "prompt_boxes", cls.dim(0));
    std::vector<int> ids = class_ids(c, cls);
    const int K = (int)ids.size();
    auto pr = c.inputs.find("prior");
    Tensor x = model.image_input(img, pr == c.inputs.end() ? nullptr : &pr->second, ctx);
    const bool single = cfg.bev_encoder == BevEncoderKind::single_conv;

    std::map<std::string, Tensor> out;
    Pro3DTaps taps;
    BoxDecoder dec(b.decode());
    auto put_frame = [&] {
        for (int l = 0; l < 4; ++l) out["c" + std::to_string(l + 2)] = taps.bev.img_feats[l];
        out["img_neck"] = taps.bev.img_neck;
        out["tokens"] = taps.tokens;
        out["image_pe"] = taps.image_pe;
    };
    if (cfg.fusion_mode == FusionMode::joint) {
        BevHeadOutputs heads;
        model.forward(x, cam, plan, boxes.data(), ids.data(), K, ctx, heads, &taps);
        put_frame();
        put_pass(out, "", taps, heads, single);
        std::vector<Box3D> rows;
        dec.decode(heads.tasks, 0, rows);
        out["boxes"] = box_rows(rows);
    } else {
        std::vector<Pro3DPromptBox> kept;
        std::vector<Pro3DPass> passes;
        model.forward_per_prompt(x, cam, plan, boxes.data(), ids.data(), K, ctx, dec, kept, &passes, true, &taps);
        put_frame();
        for (int p = 0; p < K; ++p) {
            const std::string pre = "p" + std::to_string(p) + ".";
            put_pass(out, pre, passes[p].taps, passes[p].heads, single);
            out[pre + "boxes"] = box_rows(passes[p].boxes);
        }
        std::vector<Box3D> rows;
        Tensor bp = Tensor::empty({(int64_t)kept.size()});
        for (size_t i = 0; i < kept.size(); ++i) {
            rows.push_back(kept[i].box);
            bp.data()[i] = (float)kept[i].prompt;
        }
        out["boxes"] = box_rows(rows);
        out["box_prompt"] = bp;
    }
    return out;
}

// Graph pro3d_link: the link config keys over the tiny preset (one radius per task).
std::map<std::string, Tensor> run_link(GoldenCase& c, Ctx&) {
    json lj = {{"preset", "pro3d_tiny"}};
    for (const char* k : {"prompt_classes", "class_groups", "link_iou", "fusion_mode", "tasks"}) lj[k] = key(c, k);
    lj["min_radius"] = std::vector<double>(lj["tasks"].size(), 1.0);
    const Pro3DConfig cfg = Pro3DConfig::from_json(lj, c.file.path());
    const int img_w = key_int(c, "img_w"), img_h = key_int(c, "img_h");
    const Tensor& rows = c.input("boxes");
    if (rows.ndim() != 2 || rows.dim(1) != 11) throw_input(c.file.path(), ": in/boxes must be [M, 11]");
    const Tensor& cls = c.input("prompt_classes");
    if (cls.ndim() != 1) throw_input(c.file.path(), ": in/prompt_classes must be [K]");
    const int K = (int)cls.dim(0), M = (int)rows.dim(0);
    const Tensor& pb = prompt_boxes(c, "prompt_boxes", K);
    const Tensor& intr = c.input("intrin");
    const Tensor& l2c = c.input("lidar2cam");
    if (intr.shape() != Shape{3, 3} || l2c.shape() != Shape{4, 4})
        throw_input(c.file.path(), ": in/intrin must be [3, 3] and in/lidar2cam [4, 4]");
    Mat3 Km;
    Mat4 T;
    for (int i = 0; i < 9; ++i) Km[i] = intr.data()[i];
    for (int i = 0; i < 16; ++i) T[i] = l2c.data()[i];
    std::vector<Box3D> boxes(M);
    for (int i = 0; i < M; ++i) {
        const float* r = rows.data() + i * 11;
        Box3D& o = boxes[i];
        o.x = r[0], o.y = r[1], o.z = r[2], o.dx = r[3], o.dy = r[4], o.dz = r[5], o.yaw = r[6], o.vx = r[7], o.vy = r[8];
        o.score = r[9];
        o.label = (int)r[10];
    }
    const std::vector<int> ids = class_ids(c, cls);
    const std::vector<int> glab = cfg.group_labels();
    std::vector<int> grp(K);
    for (int k = 0; k < K; ++k) {
        if (ids[k] < 0 || ids[k] >= cfg.num_classes()) throw_input(c.file.path(), ": prompt class ", ids[k]);
        grp[k] = glab[ids[k]];
    }
    std::vector<int> own;
    if (cfg.fusion_mode == FusionMode::per_prompt) {
        const Tensor& bp = c.input("box_prompt");
        if (bp.shape() != Shape{M}) throw_input(c.file.path(), ": in/box_prompt must be [M]");
        own = class_ids(c, bp);
    }
    PromptLink link;
    link_prompts(boxes, pb.data(), grp.data(), K, Km, T, img_w, img_h, cfg.link_iou, own.empty() ? nullptr : own.data(),
                 link);
    Tensor proj = Tensor::empty({M, 4}), iou = Tensor::empty({M, K}), assign = Tensor::empty({M}),
           iou2 = Tensor::empty({M}), unl = Tensor::empty({K});
    for (int i = 0; i < M; ++i) {
        for (int j = 0; j < 4; ++j) proj.data()[i * 4 + j] = (float)link.proj[i][j];
        for (int k = 0; k < K; ++k) iou.data()[i * K + k] = (float)link.iou[(size_t)i * K + k];
        assign.data()[i] = (float)link.assign[i];
        iou2.data()[i] = (float)link.iou_2d[i];
    }
    for (int k = 0; k < K; ++k) unl.data()[k] = link.unlifted[k];
    return {{"proj", proj}, {"iou", iou}, {"assign", assign}, {"iou_2d", iou2}, {"unlifted", unl}};
}

}  // namespace

std::vector<GoldenGraph> golden_graphs_pro3d() {
    return {{"pro3d_prompt_encoder", run_prompt_encoder},
            {"pro3d_fusion", run_fusion},
            {"pro3d_bev_encoder", run_bev_encoder},
            {"pro3d", run_pro3d},
            {"pro3d_link", run_link}};
}

}  // namespace p3d
