// Height-based geometry: hand-computed cases, a 3D box projected into the image and lifted back
// through the ground plane, the frustum rules (docs/bevheight-io.md), voxel-id truncation, the camera
// vector, and the golden cross-check of voxel cells computed from the engine's own geometry.
#include <catch.hpp>

#include <cmath>
#include <limits>

#include "pro3d/models/bev/export_labels.h"
#include "pro3d/models/bev/geometry.h"
#include "pro3d/models/bev/preprocess.h"
#include "weights_io/tensor_file.h"

using namespace p3d;

namespace {

// Camera 10 m above the ego origin looking straight down; image x = ego -y, image y = ego -x.
CameraModel nadir_camera() {
    Mat3 K{100, 0, 50, 0, 100, 50, 0, 0, 1};
    // camera axes in ego: x_c = (0,-1,0), y_c = (-1,0,0), z_c = (0,0,-1)
    Mat4 c2l = mat4_from_rt({0, -1, 0, -1, 0, 0, 0, 0, -1}, {0, 0, 10});
    return make_camera(K, mat4_inverse(c2l), nullptr, "nadir", 100, 100);
}

CameraModel dair_camera() {
    return read_dair_camera("tests/data/calib/dair_intrinsic.json", "tests/data/calib/dair_l2c.json");
}

}  // namespace

TEST_CASE("lifting, hand-computed: a nadir camera 10 m up", "[layer]") {
    CameraModel c = nadir_camera();
    const Mat4 I = mat4_identity();
    CHECK(c.ref_height == Approx(10));
    // principal point at height 0 -> straight below the camera
    Vec3 p = lift_pixel(c, I, I, 50, 50, 0.0);
    CHECK(p[0] == Approx(0).margin(1e-12));
    CHECK(p[1] == Approx(0).margin(1e-12));
    CHECK(p[2] == Approx(0).margin(1e-12));
    // 100 px right = 1 normalised unit = 10 m at depth 10 -> ego y = -10
    p = lift_pixel(c, I, I, 150, 50, 0.0);
    CHECK(p[1] == Approx(-10).margin(1e-12));
    // at height d = -2 the plane is 12 m below: 100 px up = ego x + 12
    p = lift_pixel(c, I, I, 50, -50, -2.0);
    CHECK(p[0] == Approx(12).margin(1e-12));
    CHECK(p[2] == Approx(-2).margin(1e-12));
    // ida: resize 0.5 -> augmented pixel (25, 25) is the original principal point
    Mat4 ida = I;
    ida[0] = ida[5] = 0.5;
    p = lift_pixel(c, ida, I, 25, 25, -1.0);
    CHECK(p[0] == Approx(0).margin(1e-12));
    CHECK(p[2] == Approx(-1).margin(1e-12));
    // bda flips the BEV y axis
    Mat4 bda = I;
    bda[5] = -1;
    p = lift_pixel(c, I, bda, 150, 50, 0.0);
    CHECK(p[1] == Approx(10).margin(1e-12));
}

TEST_CASE("a 3D box projected into the image and lifted back returns to its place", "[layer]") {
    CameraModel c = dair_camera();
    PreprocessConfig pc;  // 1920x1080 -> 1536x864 (ida = diag(0.8, 0.8, 1, 1))
    ImageAug aug = test_time_aug(pc);
    const Mat4 I = mat4_identity();
    Box3D b;
    b.x = 35.0f, b.y = -4.0f, b.z = -1.3f, b.dx = 1.9f, b.dy = 4.6f, b.dz = 1.6f, b.yaw = 0.4f;
    double corners[8][3];
    box_corners_ego(b, corners);
    for (int i = 0; i < 8; ++i) {
        Vec3 pc_cam = mat4_apply_point(c.lidar2cam, {corners[i][0], corners[i][1], corners[i][2]});
        double u, v;
        REQUIRE(c.project(pc_cam, u, v));
        // augmented pixel, then lift at the corner's own height (ego z = d for DAIR)
        const double ua = u * aug.ida[0] + aug.ida[3], va = v * aug.ida[5] + aug.ida[7];
        Vec3 back = lift_pixel(c, aug.ida, I, ua, va, corners[i][2]);
        for (int a = 0; a < 3; ++a) CHECK(back[a] == Approx(corners[i][a]).margin(1e-9));
    }
}

TEST_CASE("frustum: linspace pixels, (k/D)^1.5 height bins, dmax excluded", "[layer]") {
    BevGridConfig g;  // DAIR r101: 90 x 54 x 96
    std::vector<float> d = height_bins(g);
    REQUIRE(d.size() == 90);
    CHECK(d[0] == -2.0f);
    CHECK(d[1] == Approx(-1.99766).margin(1e-5));
    CHECK(d[45] == Approx(-1.29289).margin(1e-5));
    CHECK(d[89] == Approx(-0.03324).margin(1e-5));
    for (size_t k = 1; k < d.size(); ++k) CHECK(d[k] > d[k - 1]);
    Tensor f = create_frustum(g);
    REQUIRE(f.shape() == Shape({90, 54, 96, 4}));
    const float* p = f.data();
    CHECK(p[(0 * 54 * 96 + 0 * 96 + 95) * 4 + 0] == 1535.f);  // last column is u' = W - 1
    CHECK(p[(0 * 54 * 96 + 53 * 96 + 0) * 4 + 1] == 863.f);
    CHECK(p[(0 * 54 * 96 + 0 * 96 + 1) * 4 + 0] == Approx(16.1579).margin(1e-4));
    CHECK(p[(0 * 54 * 96 + 1 * 96 + 0) * 4 + 1] == Approx(16.2830).margin(1e-4));
    CHECK(p[(7 * 54 * 96 + 3 * 96 + 5) * 4 + 2] == d[7]);
    CHECK(p[(7 * 54 * 96 + 3 * 96 + 5) * 4 + 3] == 1.f);
    // torch.linspace tail values (n = 54: the second half counts back from the end)
    std::vector<float> v(54);
    linspace_f32(0.f, 863.f, 54, v.data());
    CHECK(v[0] == 0.f);
    CHECK(v[53] == 863.f);
}

TEST_CASE("compute_geometry (float32 matrices) agrees with the exact lifting", "[layer]") {
    CameraModel c = dair_camera();
    BevGridConfig g;
    g.d_bound = {-2.0, 0.0, 9};  // fewer bins: quick
    PreprocessConfig pc;
    ImageAug aug = test_time_aug(pc);
    const Mat4 I = mat4_identity();
    std::vector<float> xyz((size_t)g.depth() * g.fh() * g.fw() * 3);
    compute_geometry(c, aug.ida, I, g, xyz.data());
    Tensor f = create_frustum(g);
    int checked = 0;
    for (int64_t p = 0; p < (int64_t)xyz.size() / 3; ++p) {
        const float* fp = f.data() + p * 4;
        Vec3 e = lift_pixel(c, aug.ida, I, fp[0], fp[1], fp[2]);
        if (std::hypot(e[0], e[1]) > 300) continue;  // near-horizon rays: ill-conditioned, dropped anyway
        for (int a = 0; a < 3; ++a) CHECK(xyz[p * 3 + a] == Approx(e[a]).margin(2e-3).epsilon(1e-4));
        // DAIR: the ego z of a lifted point is its height bin
        CHECK(xyz[p * 3 + 2] == Approx(fp[2]).margin(2e-3));
        ++checked;
    }
    CHECK(checked > 1000);
}

TEST_CASE("voxel ids: truncation toward zero, range and z filter, non-finite dropped", "[layer]") {
    BevGridConfig g;  // x [0, 102.4, 0.4], y [-51.2, 51.2, 0.4], z [-5, 3, 8]
    VoxelIndexer v(g);
    auto cell = [&](float x, float y, float z) {
        const float p[3] = {x, y, z};
        return v(p);
    };
    CHECK(cell(0.1f, -51.1f, 0.f) == 0);
    CHECK(cell(-0.3f, -51.1f, 0.f) == 0);              // (-1 voxel, 0) truncates to index 0
    CHECK(cell(-0.41f, 0.f, 0.f) == -1);                // -1.025 -> -1: dropped
    CHECK(cell(102.39f, 51.19f, 0.f) == 255 * 256 + 255);
    CHECK(cell(102.41f, 0.f, 0.f) == -1);
    CHECK(cell(50.f, 51.21f, 0.f) == -1);
    CHECK(cell(50.f, -51.59f, 0.f) >= 0);               // y acceptance down to -51.6
    CHECK(cell(50.f, 0.f, -12.9f) >= 0);                // z acceptance (-13, 3)
    CHECK(cell(50.f, 0.f, 3.01f) == -1);
    CHECK(cell(50.f, 0.f, -13.1f) == -1);
    CHECK(cell(std::numeric_limits<float>::quiet_NaN(), 0.f, 0.f) == -1);
    CHECK(cell(std::numeric_limits<float>::infinity(), 0.f, 0.f) == -1);
    CHECK(cell(-std::numeric_limits<float>::infinity(), 0.f, 0.f) == -1);
    CHECK(cell(1e30f, 0.f, 0.f) == -1);
    // x = 0.4 * 10 + 0.2 -> column 10, y = -51.2 + 0.4 * 7 + 0.1 -> row 7
    CHECK(cell(4.2f, -48.3f, 0.f) == 7 * 256 + 10);
    BevGridConfig r50;
    r50.x_bound = {0, 102.4, 0.8};
    r50.y_bound = {-51.2, 51.2, 0.8};
    CHECK(r50.nx() == 128);
    BevGridConfig w140;
    w140.x_bound = {0, 140.8, 0.4};
    w140.y_bound = {-70.4, 70.4, 0.4};
    CHECK(w140.nx() == 352);
    CHECK(w140.ny() == 352);
}

TEST_CASE("camera vector: 27 values in HeightNet's order", "[layer]") {
    CameraModel c = dair_camera();
    PreprocessConfig pc;
    ImageAug aug = test_time_aug(pc);
    std::array<float, 27> v = camera_mlp_input(c, aug.ida, mat4_identity());
    CHECK(v[0] == (float)c.K[0]);
    CHECK(v[1] == (float)c.K[4]);
    CHECK(v[2] == (float)c.K[2]);
    CHECK(v[3] == (float)c.K[5]);
    const float ida_bda[11] = {0.8f, 0, 0, 0, 0.8f, 0, 1, 0, 0, 1, 1};
    for (int i = 0; i < 11; ++i) CHECK(v[4 + i] == ida_bda[i]);
    for (int r = 0; r < 3; ++r)
        for (int q = 0; q < 4; ++q) CHECK(v[15 + r * 4 + q] == (float)c.cam2lidar[r * 4 + q]);
}

TEST_CASE("grid config JSON: validation errors name the source", "[io]") {
    CHECK_THROWS_WITH(BevGridConfig::from_json({{"x_bound", {0, 10}}}, "cfg.json"),
                      Catch::Contains("cfg.json") && Catch::Contains("x_bound"));
    CHECK_THROWS_WITH(BevGridConfig::from_json({{"y_bound", {5, 1, 0.4}}}, "cfg.json"), Catch::Contains("lo < hi"));
    CHECK_THROWS_WITH(BevGridConfig::from_json({{"d_bound", {-2, 0, 0}}}, "cfg.json"), Catch::Contains("d_bound"));
    CHECK_THROWS_WITH(BevGridConfig::from_json({{"final_dim", {8, 8}}, {"downsample_factor", 16}}, "cfg.json"),
                      Catch::Contains("downsample_factor"));
    BevGridConfig g = BevGridConfig::from_json(BevGridConfig{}.to_json(), "x");
    CHECK(g.nx() == 256);
    CHECK(g.fh() == 54);
}

TEST_CASE("voxel cells from the engine's geometry match the reference's, except at cell borders", "[golden]") {
    // bevgeom_geometry golden: the reference (float32 torch) geometry vs compute_geometry.
    TensorFile f = TensorFile::open("tests/golden/bevgeom_geometry.safetensors");
    nlohmann::json cfg = nlohmann::json::parse(f.meta("config"));
    BevGridConfig g = BevGridConfig::from_json(cfg, f.path());
    auto get = [&](const char* n) { return f.read_f32(*f.find(n)); };
    Tensor K = get("in/K"), l2c = get("in/lidar2cam"), lo = get("in/lidar2cam_f64_lo"), ida_t = get("in/ida"),
           ref = get("out/geom");
    Mat3 k;
    Mat4 T, ida;
    for (int i = 0; i < 9; ++i) k[i] = K.data()[i];
    for (int i = 0; i < 16; ++i) T[i] = (double)l2c.data()[i] + lo.data()[i], ida[i] = ida_t.data()[i];
    CameraModel c = make_camera(k, T, nullptr, f.path(), cfg["src_hw"][1].get<int>(), cfg["src_hw"][0].get<int>());
    std::vector<float> xyz(ref.numel());
    compute_geometry(c, ida, mat4_identity(), g, xyz.data());
    VoxelIndexer v(g);
    int64_t same = 0, border = 0;
    for (int64_t p = 0; p < ref.numel() / 3; ++p) {
        const int32_t a = v(xyz.data() + p * 3), e = v(ref.data() + p * 3);
        if (a == e) {
            ++same;
            continue;
        }
        // a disagreement is only allowed when the reference point lies within 1e-4 of a cell border
        bool near = false;
        for (int ax = 0; ax < 2; ++ax) {
            const float t = (ref.data()[p * 3 + ax] - v.lo[ax]) / v.size[ax];
            near = near || std::fabs(t - std::round(t)) < 1e-4f;
        }
        CHECK(near);
        ++border;
    }
    CHECK(same > 0);
    CHECK(border <= 2);
}

TEST_CASE("a far frustum point on a voxel border lands in the reference's cell (SynRoad camera)", "[layer]") {
    // SynRoad frame 500002 (tests/data/calib/synroad_*_far.json) with the Pro3D-tiny grid: the
    // frustum point (height bin 29, row 1, column 26) of the reference (bev_geom.get_geometry on
    // bev_geom.camera_mats, float32) is at ego x = 32.0000038, 4e-6 m past the border of cells 19 /
    // 20; the reference puts it into cell (x 20, y 25, z 0). With the ground plane from the float64
    // extrinsics the engine had x = 31.99996 (cell 19) and the scores of the boxes near it moved by
    // ~0.01 (docs/models.md "Engine vs reference").
    CameraModel c = read_dair_camera("tests/data/calib/synroad_intrinsic_far.json", "tests/data/calib/synroad_l2c_far.json");
    BevGridConfig g;
    g.x_bound = {0.0, 102.4, 1.6};
    g.y_bound = {-51.2, 51.2, 1.6};
    g.d_bound = {-2.0, 0.0, 30};
    g.final_h = 288, g.final_w = 512;
    PreprocessConfig pc;
    pc.final_h = 288, pc.final_w = 512;
    ImageAug aug = test_time_aug(pc);
    std::vector<float> xyz((size_t)g.depth() * g.fh() * g.fw() * 3);
    compute_geometry(c, aug.ida, mat4_identity(), g, xyz.data());
    const float* p = xyz.data() + (((int64_t)29 * g.fh() + 1) * g.fw() + 26) * 3;
    CHECK(p[0] == Approx(32.0000038).margin(2e-5));
    CHECK(p[1] == Approx(-10.635988).margin(2e-5));
    int32_t id[3];
    VoxelIndexer(g).ids(p, 1, id);
    CHECK(id[0] == 20);
    CHECK(id[1] == 25);
    CHECK(id[2] == 0);
}

TEST_CASE("preprocessing config: image sizes are whole numbers in [1, 32768]", "[bevgeom][config]") {
    auto err = [](const nlohmann::json& j) -> std::string {
        try {
            PreprocessConfig::from_json(j, "w.safetensors (metadata 'preprocess')");
        } catch (const InputError& e) {
            return e.what();
        }
        return "";
    };
    // found by tests/fuzz (fuzz_config): 8.9e18 was converted to int (undefined behaviour)
    CHECK(err({{"final_dim", {64, 8888888888888888881.6}}}).find("'final_dim' must be [H, W] of whole numbers in [1, 32768]") !=
          std::string::npos);
    CHECK(err({{"src_dim", {4294967297ll, 1920}}}).find("'src_dim' must be [H, W]") != std::string::npos);  // wrapped to 1
    CHECK(err({{"src_dim", {1080.5, 1920}}}).find("'src_dim' must be [H, W]") != std::string::npos);
    CHECK(err({{"src_dim", {"1080", 1920}}}).find("'src_dim' must be [H, W]") != std::string::npos);
    CHECK(err({{"src_dim", {1080, 1920}}}) == "");
    CHECK(err({{"src_dim", {1080.0, 1920.0}}}) == "");  // whole numbers written as floats are accepted
    CHECK(PreprocessConfig::from_json({{"src_dim", {1080, 1920}}}, "x").src_w == 1920);
}
