// CenterPoint decoding, circle NMS (vs its naive twin), KITTI label conversion and the Python
// number format; plus the bundled bevgeom goldens.
#include <catch.hpp>

#include <cmath>
#include <filesystem>
#include <random>

#include "pro3d/models/bev/decode.h"
#include "pro3d/models/bev/export_labels.h"
#include "pro3d/models/bev/nms.h"
#include "pro3d/tools/golden/golden.h"

using namespace p3d;

namespace {

// One task with n_cls classes on an H x W map: everything zero, heatmap logits very negative.
TaskHeadOutputs empty_task(int ncls, int H, int W) {
    TaskHeadOutputs t;
    t.reg = Tensor::zeros({1, 2, H, W});
    t.height = Tensor::zeros({1, 1, H, W});
    t.dim = Tensor::zeros({1, 3, H, W});
    t.rot = Tensor::zeros({1, 2, H, W});
    t.vel = Tensor::zeros({1, 2, H, W});
    t.heatmap = Tensor::zeros({1, ncls, H, W});
    t.heatmap.fill(-20.f);
    return t;
}

void set(Tensor& t, int c, int row, int col, float v) { t.data()[(c * t.dim(2) + row) * t.dim(3) + col] = v; }

}  // namespace

TEST_CASE("decode: a single peak gives the hand-computed box", "[layer]") {
    DecodeConfig cfg;  // DAIR defaults: x = (col + reg) * 0.4, y = (row + reg) * 0.4 - 51.2
    cfg.task_classes = {1};
    cfg.min_radius = {4};
    TaskHeadOutputs t = empty_task(1, 16, 20);
    set(t.heatmap, 0, 3, 7, 2.0f);  // sigmoid(2) = 0.8808
    set(t.reg, 0, 3, 7, 0.25f);
    set(t.reg, 1, 3, 7, 0.5f);
    set(t.height, 0, 3, 7, -0.9f);
    set(t.dim, 0, 3, 7, std::log(1.8f));
    set(t.dim, 1, 3, 7, std::log(4.4f));
    set(t.dim, 2, 3, 7, std::log(1.5f));
    set(t.rot, 0, 3, 7, 1.f);  // sin
    set(t.rot, 1, 3, 7, 0.f);  // cos -> yaw = pi/2
    set(t.vel, 0, 3, 7, 0.3f);
    BoxDecoder dec(cfg);
    std::vector<Box3D> out;
    dec.decode({t}, 0, out);
    REQUIRE(out.size() == 1);
    const Box3D& b = out[0];
    CHECK(b.x == Approx(7.25 * 0.4).margin(1e-6));
    CHECK(b.y == Approx(3.5 * 0.4 - 51.2).margin(1e-5));
    CHECK(b.dx == Approx(1.8).margin(1e-6));
    CHECK(b.dy == Approx(4.4).margin(1e-6));
    CHECK(b.dz == Approx(1.5).margin(1e-6));
    CHECK(b.z == Approx(-0.9 - 0.75).margin(1e-6));  // bottom centre
    CHECK(b.yaw == Approx(M_PI / 2).margin(1e-6));
    CHECK(b.vx == Approx(0.3f));
    CHECK(b.score == Approx(1.0 / (1.0 + std::exp(-2.0))).margin(1e-6));
    CHECK(b.label == 0);
}

TEST_CASE("decode: score threshold is strict, the centre range inclusive, labels global", "[layer]") {
    DecodeConfig cfg;
    cfg.task_classes = {1, 2};
    cfg.min_radius = {0.f, 0.f};
    cfg.post_center_range = {0.0, -51.2, -10.0, 4.0, 51.2, 10.0};
    TaskHeadOutputs a = empty_task(1, 8, 16), b = empty_task(2, 8, 16);
    set(a.heatmap, 0, 0, 10, 1.f);  // x = 4.0: on the inclusive range border -> kept
    set(a.heatmap, 0, 0, 11, 1.f);  // x = 4.4: outside -> dropped
    set(b.heatmap, 1, 2, 3, 0.5f);  // task 1, local class 1 -> global label 2
    set(b.heatmap, 0, 4, 4, std::log(0.1f / 0.9f));  // sigmoid = 0.1 (as float): not > 0.1
    BoxDecoder dec(cfg);
    std::vector<Box3D> out;
    dec.decode({a, b}, 0, out);
    REQUIRE(out.size() == 2);
    CHECK(out[0].label == 0);
    CHECK(out[0].x == Approx(4.0));
    CHECK(out[1].label == 2);
    CHECK(out[1].x == Approx(1.2));
    // max_num larger than H*W is clamped (torch.topk would refuse)
    cfg.max_num = 10000;
    BoxDecoder big(cfg);
    big.decode({a, b}, 0, out);
    CHECK(out.size() == 2);
    // wrong head shapes are contract errors
    TaskHeadOutputs bad = empty_task(1, 8, 16);
    bad.dim = Tensor::zeros({1, 2, 8, 16});
    CHECK_THROWS_AS(dec.decode({bad, b}, 0, out), ShapeError);
}

TEST_CASE("decode config: validation", "[io]") {
    CHECK_THROWS_WITH(DecodeConfig::from_json({{"min_radius", {1, 2}}}, "m.json"),
                      Catch::Contains("m.json") && Catch::Contains("min_radius"));
    CHECK_THROWS_WITH(DecodeConfig::from_json({{"max_num", "many"}}, "m.json"), Catch::Contains("m.json"));
    CHECK_THROWS_WITH(DecodeConfig::from_json({{"task_classes", {1, 0, 2, 1, 2, 2}}}, "m.json"),
                      Catch::Contains("task_classes"));
}

TEST_CASE("circle NMS: squared distance <= threshold suppresses, keep order by score, post_max", "[kernel]") {
    // boxes at x = 0, 2, 4.5 with scores 0.9, 0.8, 0.7; thresh 4 (radius 2): box 1 at distance^2 4 is suppressed
    const float x[3] = {0.f, 2.f, 4.5f}, y[3] = {0.f, 0.f, 0.f}, s[3] = {0.9f, 0.8f, 0.7f};
    std::vector<int32_t> order, keep;
    std::vector<uint8_t> sup;
    circle_nms(x, y, s, 3, 4.f, 83, order, sup, keep);
    REQUIRE(keep == std::vector<int32_t>{0, 2});
    circle_nms(x, y, s, 3, 3.99f, 83, order, sup, keep);
    CHECK(keep == std::vector<int32_t>{0, 1, 2});
    circle_nms(x, y, s, 3, 0.f, 2, order, sup, keep);
    CHECK(keep == std::vector<int32_t>{0, 1});
    // random sets vs the naive twin
    std::mt19937 rng(5);
    std::uniform_real_distribution<float> u(0.f, 10.f), us(0.f, 1.f);
    for (int n : {0, 1, 2, 7, 50, 301}) {
        std::vector<float> xs(n), ys(n), ss(n);
        for (int i = 0; i < n; ++i) xs[i] = u(rng), ys[i] = u(rng), ss[i] = us(rng);
        for (float th : {0.175f, 1.f, 12.f})
            for (int pm : {1, 83}) {
                circle_nms(xs.data(), ys.data(), ss.data(), n, th, pm, order, sup, keep);
                CHECK(keep == circle_nms_ref(xs.data(), ys.data(), ss.data(), n, th, pm));
            }
    }
}

TEST_CASE("py_round4 prints like Python's str(round(v, 4))", "[io]") {
    CHECK(py_round4(1.5) == "1.5");
    CHECK(py_round4(2.0) == "2.0");
    CHECK(py_round4(0.0) == "0.0");
    CHECK(py_round4(-0.00001) == "-0.0");
    CHECK(py_round4(0.0001) == "0.0001");
    CHECK(py_round4(-3.14159265) == "-3.1416");
    CHECK(py_round4(1920.0) == "1920.0");
    CHECK(py_round4(12.34565) == "12.3456");  // binary value 12.34564999... is below the tie
    CHECK(py_round4(0.12345) == "0.1235");    // 0.12345 is 0.123450000000000004174...
}

TEST_CASE("KITTI export: hand-computed line (frames, h w l order, ry, score cut, class map)", "[io]") {
    // camera at ego (0, 0, 5) looking along ego +x, level (no pitch): cam = (-y, -(z - 5), x)
    Mat3 K{1000, 0, 960, 0, 1000, 540, 0, 0, 1};
    Mat4 c2l = mat4_from_rt({0, 0, 1, -1, 0, 0, 0, -1, 0}, {0, 0, 5});
    CameraModel cam = make_camera(K, mat4_inverse(c2l), nullptr, "level");
    Box3D car;
    car.x = 20, car.y = 0, car.z = 0, car.dx = 1.8f, car.dy = 4.5f, car.dz = 1.5f, car.yaw = 0, car.score = 0.9f;
    car.label = 0;  // car
    Box3D low = car;
    low.score = 0.45f;  // not > 0.45
    Box3D cone = car;
    cone.label = 9;  // traffic_cone: not in the DAIR map
    DecodeConfig dc;
    std::vector<ExportedBox> ex = export_boxes({car, low, cone}, dc.class_names, cam, LabelExportConfig::dair());
    REQUIRE(ex.size() == 1);
    const ExportedBox& e = ex[0];
    CHECK(e.cam_x == Approx(0).margin(1e-9));
    CHECK(e.cam_y == Approx(5).margin(1e-9));
    CHECK(e.cam_z == Approx(20).margin(1e-9));
    CHECK(e.ry == Approx(M_PI / 2));
    // heading along ego +x = camera +z: yaw_cam = atan2(-dz, dx) = -pi/2; alpha = -pi/2 - atan2(0, 20)
    // = -pi/2, normalize_angle: atan(tan(-pi/2)) ~ -pi/2, cos >= 0 -> stays
    CHECK(std::fabs(std::fabs(e.alpha) - M_PI / 2) < 1e-6);
    // 2D box: length 4.5 along the optical axis, width 1.8 across: u = 960 +- 1000 * 0.9 / (20 - 2.25)
    CHECK(e.x1 == Approx(960 - 900 / 17.75).margin(1e-6));
    CHECK(e.x2 == Approx(960 + 900 / 17.75).margin(1e-6));
    CHECK(e.y2 == Approx(540 + 5000 / 17.75).margin(1e-6));
    std::string line = kitti_label_text(ex);
    INFO(line);
    CHECK(line.rfind("Car 0 0 ", 0) == 0);
    // columns 8-10 = h, w (box[3]), l (box[4]); x is +-0 (printed "-0.0" like Python for a tiny negative)
    CHECK(line.find(" 1.5 1.8 4.5 ") != std::string::npos);
    CHECK(line.find(" 5.0 20.0 1.5708 0.9\n") != std::string::npos);
    nlohmann::json j = detections_json(ex);
    CHECK(j["objects"].size() == 1);
    CHECK(j["objects"][0]["class"] == "Car");
    CHECK(j["objects"][0]["ego"]["l"].get<double>() == Approx(4.5));
    CHECK(j["objects"][0]["camera"]["z"].get<double>() == Approx(20));
    // Rope3D map: truck -> Bus
    Box3D truck = car;
    truck.label = 1;
    CHECK(export_boxes({truck}, dc.class_names, cam, LabelExportConfig::rope3d())[0].type == "Bus");
    CHECK(export_boxes({truck}, dc.class_names, cam, LabelExportConfig::dair())[0].type == "Car");
}

TEST_CASE("label_export metadata: each key replaces its default alone", "[bevgeom]") {
    LabelExportConfig base = LabelExportConfig::dair();
    base.class_map["vehicle"] = "Car";  // as Pro3D's default map adds
    LabelExportConfig c = LabelExportConfig::from_json(nlohmann::json{{"score_threshold", 0.3}}, "w", base);
    CHECK(c.score_threshold == Approx(0.3f));
    CHECK(c.class_map == base.class_map);
    c = LabelExportConfig::from_json(nlohmann::json{{"class_map", {{"car", "Car"}}}}, "w", base);
    CHECK(c.score_threshold == Approx(0.45f));
    CHECK(c.class_map.size() == 1);
    CHECK_THROWS_AS(LabelExportConfig::from_json(nlohmann::json{{"score_threshold", "high"}}, "w", base), InputError);
    CHECK_THROWS_AS(LabelExportConfig::from_json(nlohmann::json::array(), "w", base), InputError);
}

TEST_CASE("bundled bevgeom goldens pass", "[golden]") {
    int n = 0;
    for (const auto& e : std::filesystem::directory_iterator("tests/golden")) {
        const std::string name = e.path().filename().string();
        if (name.rfind("bevgeom_", 0) != 0) continue;
        GoldenReport r = run_golden(e.path().string());
        INFO(name << ": " << r.error);
        for (const CompareResult& o : r.outputs) INFO(o.name << " " << o.detail);
        CHECK(r.pass);
        ++n;
    }
    CHECK(n >= 9);
}
