// Golden-graph runners for the bevgeom area (reference/p3d_ref/graphs/bevgeom.py): preprocessing,
// frustum + geometry + camera vector, voxel pooling, decode + circle NMS, KITTI label rows.
#include <cstdlib>
#include <string>

#include <opencv2/core.hpp>

#include "engine/check.h"
#include "pro3d/models/bev/decode.h"
#include "pro3d/models/bev/export_labels.h"
#include "pro3d/models/bev/geometry.h"
#include "pro3d/models/bev/preprocess.h"
#include "pro3d/models/bev/voxel_pool.h"
#include "pro3d/tools/golden/golden.h"

namespace p3d {

namespace {

Mat4 mat4_of(const Tensor& t, const Tensor* lo = nullptr) {
    P3D_CHECK(t.numel() == 16, "expected a 4x4 matrix, got ", t.shape().to_string());
    Mat4 m;
    for (int i = 0; i < 16; ++i) m[i] = (double)t.data()[i] + (lo ? (double)lo->data()[i] : 0.0);
    return m;
}

Mat3 mat3_of(const Tensor& t) {
    P3D_CHECK(t.numel() == 9, "expected a 3x3 matrix, got ", t.shape().to_string());
    Mat3 m;
    for (int i = 0; i < 9; ++i) m[i] = t.data()[i];
    return m;
}

std::pair<int, int> hw_of(const nlohmann::json& cfg, const char* key) {
    const auto& v = cfg.at(key);
    return {v.at(0).get<int>(), v.at(1).get<int>()};
}

Tensor from_vec(const std::vector<float>& v, const Shape& s) {
    Tensor t = Tensor::empty(s);
    std::copy(v.begin(), v.end(), t.data());
    return t;
}

std::map<std::string, Tensor> run_preprocess(GoldenCase& c, Ctx&) {
    nlohmann::json j = c.config;
    auto [sh, sw] = hw_of(j, "src_hw");
    j["src_dim"] = {sh, sw};
    PreprocessConfig pc = PreprocessConfig::from_json(j, c.file.path());
    const Tensor& img = c.input("image");  // [H, W, 3] uint8 values
    P3D_CHECK(img.ndim() == 3 && img.dim(2) == 3, "in/image must be [H, W, 3]");
    cv::Mat m((int)img.dim(0), (int)img.dim(1), CV_8UC3);
    for (int64_t i = 0; i < img.numel(); ++i) m.data[i] = (uint8_t)img.data()[i];
    Preprocessor pre(pc);
    Tensor out = Tensor::empty({3, pc.final_h, pc.final_w});
    pre.run(m, out.data(), c.file.path());
    Tensor ida = Tensor::empty({4, 4});
    for (int i = 0; i < 16; ++i) ida.data()[i] = (float)pre.aug().ida[i];
    return {{"img", out}, {"ida", ida}};
}

CameraModel golden_camera(GoldenCase& c) {
    auto [sh, sw] = hw_of(c.config, "src_hw");
    const Mat3 K = mat3_of(c.input("K"));
    if (c.config.value("format", std::string("dair")) == "rope3d") {
        const Tensor& d = c.input("denorm");
        return make_rope3d_camera(K, {d.data()[0], d.data()[1], d.data()[2], d.data()[3]}, c.file.path());
    }
    const Tensor& lo = c.input("lidar2cam_f64_lo");
    return make_camera(K, mat4_of(c.input("lidar2cam"), &lo), nullptr, c.file.path(), sw, sh);
}

std::map<std::string, Tensor> run_geometry(GoldenCase& c, Ctx&) {
    BevGridConfig g = BevGridConfig::from_json(c.config, c.file.path());
    CameraModel cam = golden_camera(c);
    const Mat4 ida = mat4_of(c.input("ida")), bda = mat4_of(c.input("bda"));
    Tensor geom = Tensor::empty({g.depth(), g.fh(), g.fw(), 3});
    compute_geometry(cam, ida, bda, g, geom.data());
    std::array<float, 27> mlp = camera_mlp_input(cam, ida, bda);
    Tensor s2e = Tensor::empty({4, 4}), s2v = Tensor::zeros({4, 4}), ref = Tensor::empty({1});
    for (int i = 0; i < 16; ++i) s2e.data()[i] = (float)cam.cam2lidar[i];
    for (int r = 0; r < 3; ++r)
        for (int q = 0; q < 3; ++q) s2v.data()[r * 4 + q] = (float)cam.sensor2virtual[r * 3 + q];
    s2v.data()[15] = 1.f;
    ref.data()[0] = (float)cam.ref_height;
    return {{"frustum", create_frustum(g)},
            {"geom", geom},
            {"mlp_input", from_vec(std::vector<float>(mlp.begin(), mlp.end()), {27})},
            {"sensor2ego", s2e},
            {"sensor2virtual", s2v},
            {"reference_height", ref}};
}

std::map<std::string, Tensor> run_voxel_pool(GoldenCase& c, Ctx& ctx) {
    BevGridConfig g = BevGridConfig::from_json(c.config, c.file.path());
    const Tensor& geom = c.input("geom");     // [B, D, H, W, 3]
    const Tensor& prob = c.input("prob");     // [B, D, H, W]
    const Tensor& context = c.input("context");  // [B, C, H, W]
    P3D_CHECK(geom.ndim() == 5 && geom.dim(4) == 3, "in/geom must be [B, D, H, W, 3]");
    const int B = (int)geom.dim(0), D = (int)geom.dim(1), H = (int)geom.dim(2), W = (int)geom.dim(3);
    const int64_t P = (int64_t)D * H * W;
    std::vector<FrustumPlan> plans;
    std::vector<const FrustumPlan*> ptrs;
    Tensor ids = Tensor::empty(geom.shape());
    VoxelIndexer vox(g);
    std::vector<int32_t> raw(P * 3);
    for (int b = 0; b < B; ++b) {
        const float* xyz = geom.data() + b * P * 3;
        plans.push_back(build_frustum_plan_from_points(xyz, D, H, W, g));
        vox.ids(xyz, P, raw.data());
        for (int64_t i = 0; i < P * 3; ++i) ids.data()[b * P * 3 + i] = (float)raw[i];
    }
    for (const FrustumPlan& p : plans) ptrs.push_back(&p);
    Tensor bev = voxel_pool_fused(prob, context, ptrs, ctx);
    return {{"voxel_ids", ids}, {"bev", bev.clone()}};
}

std::map<std::string, Tensor> run_decode(GoldenCase& c, Ctx&) {
    DecodeConfig dc = DecodeConfig::from_json(c.config, c.file.path());
    std::vector<TaskHeadOutputs> tasks(dc.task_classes.size());
    for (size_t t = 0; t < tasks.size(); ++t) {
        const std::string p = "task" + std::to_string(t) + "/";
        tasks[t] = {c.input(p + "reg"), c.input(p + "height"), c.input(p + "dim"),
                    c.input(p + "rot"), c.input(p + "vel"),    c.input(p + "heatmap")};
    }
    BoxDecoder dec(dc);
    std::vector<float> rows;
    std::vector<Box3D> boxes;
    const int B = (int)tasks[0].heatmap.dim(0);
    for (int b = 0; b < B; ++b) {
        dec.decode(tasks, b, boxes);
        for (const Box3D& x : boxes) {
            const float r[12] = {x.x,   x.y,  x.z,  x.dx,    x.dy,           x.dz,
                                 x.yaw, x.vx, x.vy, x.score, (float)x.label, (float)b};
            rows.insert(rows.end(), r, r + 12);
        }
    }
    return {{"boxes", from_vec(rows, {(int64_t)rows.size() / 12, 12})}};
}

std::map<std::string, Tensor> run_labels(GoldenCase& c, Ctx&) {
    auto [sh, sw] = hw_of(c.config, "src_hw");
    const Tensor& lo = c.input("lidar2cam_f64_lo");
    CameraModel cam = make_camera(mat3_of(c.input("K")), mat4_of(c.input("lidar2cam"), &lo), nullptr, c.file.path(), sw, sh);
    const Tensor& bt = c.input("boxes");
    const Tensor& st = c.input("scores");
    const Tensor& lt = c.input("labels");
    std::vector<Box3D> boxes;
    for (int64_t i = 0; i < bt.dim(0); ++i) {
        const float* r = bt.data() + i * 9;
        Box3D b{r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], st.data()[i], (int)lt.data()[i]};
        boxes.push_back(b);
    }
    LabelExportConfig lc;
    lc.score_threshold = c.config.value("score_threshold", 0.45f);
    DecodeConfig dc;
    std::vector<ExportedBox> ex = export_boxes(boxes, dc.class_names, cam, lc);
    // parse the text back, so the rows test the printed (rounded) values
    static const char* kTypes[] = {"Car", "Pedestrian", "Cyclist", "Bus"};
    std::string text = kitti_label_text(ex);
    std::vector<float> rows;
    size_t b = 0;
    while (b < text.size()) {
        size_t e = text.find('\n', b);
        std::string line = text.substr(b, e - b);
        b = e + 1;
        char type[32];
        double v[15];
        int n = std::sscanf(line.c_str(), "%31s %lf %lf %lf %lf %lf %lf %lf %lf %lf %lf %lf %lf %lf %lf %lf", type, &v[0],
                            &v[1], &v[2], &v[3], &v[4], &v[5], &v[6], &v[7], &v[8], &v[9], &v[10], &v[11], &v[12],
                            &v[13], &v[14]);
        P3D_CHECK(n == 16, "label line has ", n, " fields: ", line);
        int ti = -1;
        for (int k = 0; k < 4; ++k)
            if (std::string(type) == kTypes[k]) ti = k;
        rows.push_back((float)ti);
        for (int k = 2; k < 15; ++k) rows.push_back((float)v[k]);
    }
    return {{"kitti", from_vec(rows, {(int64_t)rows.size() / 14, 14})}};
}

}  // namespace

std::vector<GoldenGraph> golden_graphs_bevgeom() {
    return {{"bevgeom_preprocess", run_preprocess},
            {"bevgeom_geometry", run_geometry},
            {"bevgeom_voxel_pool", run_voxel_pool},
            {"bevgeom_decode", run_decode},
            {"bevgeom_labels", run_labels}};
}

}  // namespace p3d
