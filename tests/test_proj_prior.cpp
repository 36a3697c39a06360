// The proj-prior baseline (pro3d/models/pro3d/proj_prior.h) against geometry derived by hand: a
// camera at height h on the ego z axis, looking along ego +x, pitched down by theta. Its optical
// axis meets the ground at distance h / tan(theta); a pixel row fy tan(alpha) below the principal
// point at h / tan(theta + alpha); a column offset a = (u - cx) / fx on the principal row at
// ego (h / tan(theta), -h a / sin(theta), 0).
#include <catch.hpp>

#include <cmath>

#include "engine/check.h"
#include "pro3d/models/bev/export_labels.h"
#include "pro3d/models/pro3d/proj_prior.h"

using namespace p3d;

namespace {

constexpr double kH = 6.0, kPi = 3.14159265358979323846;
constexpr double kFx = 1000, kFy = 1100, kCx = 960, kCy = 540;
const double kTheta = 12.0 * kPi / 180.0;

// Camera axes in ego: x_c = (0, -1, 0), y_c = (-sin, 0, -cos), z_c = (cos, 0, -sin); centre (0, 0, h).
CameraModel pitched_camera() {
    const double s = std::sin(kTheta), c = std::cos(kTheta);
    const Mat3 K{kFx, 0, kCx, 0, kFy, kCy, 0, 0, 1};
    // rows of R_l2c are the camera axes in ego; t = -R_l2c (0, 0, h) = (0, h cos, h sin)
    const Mat4 T{0, -1, 0, 0, -s, 0, -c, kH * c, c, 0, -s, kH * s, 0, 0, 0, 1};
    return make_camera(K, T, nullptr, "pitched test camera", 1920, 1080);
}

int cls(const ProjPriorConfig& c, const std::string& name) {
    const auto& pc = c.classes.prompt_classes;
    for (size_t i = 0; i < pc.size(); ++i)
        if (pc[i] == name) return (int)i;
    FAIL("no class " << name);
    return -1;
}

}  // namespace

TEST_CASE("proj-prior: the principal row lands at h / tan(pitch), bottom edge on the 2D bottom row", "[proj_prior]") {
    const CameraModel cam = pitched_camera();
    const ProjPriorConfig cfg;
    const Prompt2D p{900, 400, 1020, (float)kCy, cls(cfg, "car"), 0.8f};
    Box3D b;
    REQUIRE(proj_prior_lift(p, cfg, cam, b));
    const double D = kH / std::tan(kTheta);  // 28.23 m
    // car 1.9 x 4.5 x 1.6, yaw 0 (along the viewing direction): centre half a length beyond G
    CHECK(b.x == Approx(D + 4.5 / 2).margin(1e-4));
    CHECK(b.y == Approx(0).margin(1e-5));
    CHECK(b.z == Approx(0).margin(1e-5));
    CHECK(b.dx == Approx(1.9f));
    CHECK(b.dy == Approx(4.5f));
    CHECK(b.dz == Approx(1.6f));
    CHECK(b.yaw == 0.0f);
    CHECK(b.score == 0.8f);
    CHECK(b.label == 0);  // vehicle
    double r[4];
    box_image_rect(b, cam.K, cam.lidar2cam, 1920, 1080, r);
    CHECK(std::abs(r[3] - kCy) < 1.0);  // the near bottom edge projects onto the 2D box's bottom row
    CHECK(r[1] < kCy);                  // the rest of the box lies above it
}

TEST_CASE("proj-prior: a row alpha below the principal point lands at h / tan(pitch + alpha)", "[proj_prior]") {
    const CameraModel cam = pitched_camera();
    const ProjPriorConfig cfg;
    const double alpha = 5.0 * kPi / 180.0;
    const float v = (float)(kCy + kFy * std::tan(alpha));
    const Prompt2D p{940, v - 60, 980, v, cls(cfg, "pedestrian"), 0.9f};
    Box3D b;
    REQUIRE(proj_prior_lift(p, cfg, cam, b));
    const double D = kH / std::tan(kTheta + alpha);
    CHECK(b.x == Approx(D + 0.3).margin(2e-3));  // float32 bottom row: ~1e-4 px -> < 1e-3 m
    CHECK(b.y == Approx(0).margin(1e-5));
    CHECK(b.label == 2);  // pedestrian
    double r[4];
    box_image_rect(b, cam.K, cam.lidar2cam, 1920, 1080, r);
    CHECK(std::abs(r[3] - v) < 1.0);
}

TEST_CASE("proj-prior: facing the camera off axis", "[proj_prior]") {
    const CameraModel cam = pitched_camera();
    ProjPriorConfig cfg;
    cfg.yaw_prior = YawPrior::facing_camera;
    const double u = 1460, a = (u - kCx) / kFx;  // 500 px right of the axis
    const Prompt2D p{(float)u - 100, 300, (float)u + 100, (float)kCy, cls(cfg, "bus"), 1.0f};
    Box3D b;
    REQUIRE(proj_prior_lift(p, cfg, cam, b));
    const double gx = kH / std::tan(kTheta), gy = -kH * a / std::sin(kTheta);
    const double phi = std::atan2(gy, gx);  // = atan2(-a, cos(theta))
    CHECK(phi == Approx(std::atan2(-a, std::cos(kTheta))));
    CHECK(b.yaw == Approx(phi).margin(1e-6));
    CHECK(b.x == Approx(gx + 5.5 * std::cos(phi)).margin(1e-4));  // bus l = 11: centre l/2 beyond G
    CHECK(b.y == Approx(gy + 5.5 * std::sin(phi)).margin(1e-4));
    // off axis the near edge is not parallel to the image rows (a ground point's row depends on
    // its ego x only), so the 2D bottom row is set by its nearer end: no row check here
    // yaw fixed at 0 instead: the footprint's support along e is l/2 |cos phi| + w/2 |sin phi|
    ProjPriorConfig fixed;
    Box3D f;
    REQUIRE(proj_prior_lift(p, fixed, cam, f));
    const double s = 5.5 * std::abs(std::cos(phi)) + 1.4 * std::abs(std::sin(phi));
    CHECK(f.yaw == 0.0f);
    CHECK(f.x == Approx(gx + s * std::cos(phi)).margin(1e-4));
    CHECK(f.y == Approx(gy + s * std::sin(phi)).margin(1e-4));
}

TEST_CASE("proj-prior: rays above the horizon or beyond max_range are unlifted", "[proj_prior]") {
    const CameraModel cam = pitched_camera();
    const ProjPriorConfig cfg;
    // the horizon is fy tan(theta) above the principal row
    const float horizon = (float)(kCy - kFy * std::tan(kTheta));
    Box3D b;
    CHECK_FALSE(proj_prior_lift({900, 0, 1000, horizon - 5, 0, 1}, cfg, cam, b));
    // just below the horizon: the ground is farther than 250 m
    const float far_row = (float)(kCy + kFy * std::tan(std::atan(kH / 300.0) - kTheta));
    CHECK_FALSE(proj_prior_lift({900, 0, 1000, far_row, 0, 1}, cfg, cam, b));
    ProjPriorConfig wide = cfg;
    wide.max_range = 400;
    REQUIRE(proj_prior_lift({900, 0, 1000, far_row, 0, 1}, wide, cam, b));
    CHECK(b.x == Approx(300 + 2.25).margin(0.5));

    ProjPriorDetector det(cfg, CalibFormat::dair);
    const std::vector<Prompt2D> prompts = {{900, 0, 1000, horizon - 5, cls(cfg, "car"), 0.9f},
                                           {900, 400, 1020, (float)kCy, cls(cfg, "truck"), 0.7f},
                                           {900, 500, 1000, 600, cls(cfg, "tricyclist"), 0.6f}};
    Pro3DFrameResult r;
    det.run(cam, prompts, 1920, 1080, r, "test");
    REQUIRE(r.exported.size() == 2);
    CHECK(r.unlifted == std::vector<int>{0});
    CHECK(r.prompt_of == std::vector<int>{1, 2});
    CHECK(r.exported[0].type == "Car");      // truck under the DAIR map
    CHECK(r.exported[0].l == Approx(9.0));
    CHECK(r.exported[1].type == "Cyclist");  // tricyclist
    CHECK(r.exported[1].ego.label == 1);
    CHECK(r.exported[0].score == 0.7f);
    ProjPriorDetector rope(cfg, CalibFormat::rope3d);
    rope.run(cam, prompts, 1920, 1080, r, "test");
    REQUIRE(r.exported.size() == 2);
    CHECK(r.exported[0].type == "Bus");  // truck under the Rope3D map
}

TEST_CASE("proj-prior: config keys", "[proj_prior]") {
    const nlohmann::json j = {{"prior", {{"car", {{"l", 4.0}, {"yaw", 0.5}}}}},
                              {"yaw_prior", "facing_camera"},
                              {"max_range", 120},
                              {"score_threshold", 0.2}};
    const ProjPriorConfig c = ProjPriorConfig::from_json(j, "cfg.json");
    CHECK(c.prior.at("car").l == 4.0);
    CHECK(c.prior.at("car").w == 1.9);  // untouched field keeps its default
    CHECK(c.prior.at("car").yaw == 0.5);
    CHECK(c.yaw_prior == YawPrior::facing_camera);
    CHECK(c.max_range == 120);
    CHECK(c.score_threshold == 0.2f);
    CHECK_THROWS_AS(ProjPriorConfig::from_json({{"size", 1}}, "cfg.json"), InputError);
    CHECK_THROWS_AS(ProjPriorConfig::from_json({{"prior", {{"tram", {{"l", 1}}}}}}, "cfg.json"), InputError);
    CHECK_THROWS_AS(ProjPriorConfig::from_json({{"prior", {{"car", {{"w", -1}}}}}}, "cfg.json"), InputError);
    CHECK_THROWS_AS(ProjPriorConfig::from_json({{"yaw_prior", "random"}}, "cfg.json"), InputError);
}
