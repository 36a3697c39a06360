// Golden-graph runners for the bev area (reference: reference/p3d_ref/graphs/bev.py).
#include <string>

#include "engine/check.h"
#include "engine/kernels/deform_conv2d.h"
#include "pro3d/models/bev/decode.h"
#include "pro3d/models/bev/height_net.h"
#include "pro3d/models/bev/model.h"
#include "pro3d/models/bev/voxel_pool.h"
#include "pro3d/tools/golden/golden.h"

namespace p3d {

namespace {

int cfg_int(const GoldenCase& c, const char* key, int lo, int hi) {
    if (!c.config.contains(key) || !c.config[key].is_number_integer())
        throw_input(c.file.path(), ": config key '", key, "': missing or not an integer");
    const int v = c.config[key].get<int>();
    if (v < lo || v > hi) throw_input(c.file.path(), ": config key '", key, "': ", v, " outside [", lo, ", ", hi, "]");
    return v;
}

std::map<std::string, Tensor> run_dcn(GoldenCase& c, Ctx& ctx) {
    const Tensor& x = c.input("x");
    if (x.ndim() != 4) throw_input(c.file.path(), ": in/x must be [N, C, H, W]");
    const int groups = cfg_int(c, "groups", 1, 1 << 16);
    if (x.dim(1) % groups) throw_input(c.file.path(), ": config key 'groups': does not divide ", x.dim(1), " channels");
    DeformConv2d dcn;
    dcn.load(c.ws, "dcn", (int)x.dim(1), groups);
    Tensor off = dcn.offset.forward(x, ctx);
    Tensor y = dcn.forward(x, ctx);
    return {{"offset", off}, {"y", y}};
}


// Runs a loaded model on in/img (with use_prior: and in/prior, through image_input), in/cam_vec
// and the reference geometry in/geom_xyz; every stage and the decoded boxes per sample as outputs.
std::map<std::string, Tensor> run_model(const BevHeightModel& model, GoldenCase& c, Ctx& ctx) {
    const BevHeightConfig& cfg = model.config();
    const Tensor& img = c.input("img");
    const Tensor& cam = c.input("cam_vec");
    const Tensor& geom = c.input("geom_xyz");
    if (img.shape() != Shape{img.dim(0), 3, cfg.final_h, cfg.final_w})
        throw_input(c.file.path(), ": in/img is ", img.shape().to_string(), ", the config needs [B, 3, ", cfg.final_h,
                    ", ", cfg.final_w, "]");
    if (cam.shape() != Shape{img.dim(0), 27})
        throw_input(c.file.path(), ": in/cam_vec is ", cam.shape().to_string(), ", expected [", img.dim(0), ", 27]");
    const int D = cfg.num_bins(), H = cfg.feat_h(), W = cfg.feat_w();
    if (geom.shape() != Shape{D, H, W, 3})
        throw_input(c.file.path(), ": in/geom_xyz is ", geom.shape().to_string(), ", the config needs [", D, ", ", H,
                    ", ", W, ", 3]");
    const FrustumPlan plan = build_frustum_plan_from_points(geom.data(), D, H, W, cfg.grid());
    const Tensor* prior = nullptr;
    if (cfg.use_prior) {
        prior = &c.input("prior");
        if (prior->shape() != img.shape())
            throw_input(c.file.path(), ": in/prior is ", prior->shape().to_string(), ", in/img ", img.shape().to_string());
    }
    BevHeightTaps taps;
    BevHeadOutputs heads;
    model.forward(model.image_input(img, prior, ctx), cam, plan, ctx, heads, &taps);

    std::map<std::string, Tensor> out;
    for (int l = 0; l < 4; ++l) out[std::string("c").append(std::to_string(l + 2))] = taps.img_feats[l];
    out["img_neck"] = taps.img_neck;
    put_bev_taps(out, "", taps, heads, true);
    BoxDecoder dec(cfg.decode());
    std::vector<Box3D> boxes;
    for (int b = 0; b < (int)img.dim(0); ++b) {
        dec.decode(heads.tasks, b, boxes);
        out["boxes" + std::to_string(b)] = box_rows(boxes);
    }
    return out;
}

// Graphs bev_network / bev_network_prior (config use_prior true): model config = golden config
// minus the camera keys, image size from in/img.
std::map<std::string, Tensor> run_network(GoldenCase& c, Ctx& ctx) {
    const Tensor& img = c.input("img");
    if (img.ndim() != 4 || img.dim(1) != 3) throw_input(c.file.path(), ": in/img must be [B, 3, H, W]");
    nlohmann::json mj = c.config;
    if (!mj.is_object()) throw_input(c.file.path(), ": config must be a JSON object");
    for (const char* k : {"cam_height", "cam_pitch_deg", "cam_yaw_deg", "focal", "orig_scale"}) mj.erase(k);
    mj["final_h"] = img.dim(2);
    mj["final_w"] = img.dim(3);
    BevHeightModel model;
    model.load(c.ws, BevHeightConfig::from_json(mj, c.file.path()));
    return run_model(model, c, ctx);
}

// Graph bevheight: an exported weights file (reference/export.py --ckpt) with in/ and out/
// tensors added; the model is built exactly as the CLI builds it (config from the metadata,
// buffers checked, every tensor used).
std::map<std::string, Tensor> run_bevheight(GoldenCase& c, Ctx& ctx) {
    BevHeightModel model;
    model.load(c.ws);
    return run_model(model, c, ctx);
}

}  // namespace

void put_bev_taps(std::map<std::string, Tensor>& out, const std::string& p, const BevHeightTaps& taps,
                  const BevHeadOutputs& heads, bool trunk) {
    out[p + "height_logits"] = taps.height_logits;
    out[p + "context"] = taps.context;
    out[p + "height_prob"] = taps.height_prob;
    out[p + "bev"] = taps.bev;
    if (trunk) {
        for (size_t s = 0; s < taps.trunk.size(); ++s) out[p + "trunk" + std::to_string(s)] = taps.trunk[s];
        out[p + "bev_neck"] = taps.bev_neck;
    }
    out[p + "shared"] = taps.shared;
    for (int t = 0; t < heads.num_tasks; ++t) {
        const TaskHeadOutputs& o = heads.tasks[t];
        const std::string q = p + "task" + std::to_string(t) + ".";
        out[q + "reg"] = o.reg;
        out[q + "height"] = o.height;
        out[q + "dim"] = o.dim;
        out[q + "rot"] = o.rot;
        out[q + "vel"] = o.vel;
        out[q + "heatmap"] = o.heatmap;
    }
}

Tensor box_rows(const std::vector<Box3D>& boxes) {
    Tensor t = Tensor::empty({(int64_t)boxes.size(), 11});
    for (size_t i = 0; i < boxes.size(); ++i) {
        const Box3D& b = boxes[i];
        const float r[11] = {b.x, b.y, b.z, b.dx, b.dy, b.dz, b.yaw, b.vx, b.vy, b.score, (float)b.label};
        for (int k = 0; k < 11; ++k) t.data()[i * 11 + k] = r[k];
    }
    return t;
}

std::vector<GoldenGraph> golden_graphs_bev() {
    return {{"bev_dcn", run_dcn},
            {"bev_network", run_network},
            {"bev_network_prior", run_network},
            {"bevheight", run_bevheight}};
}

}  // namespace p3d
