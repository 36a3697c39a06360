// Camera model and calibration readers: DAIR-V2X-I JSON, KITTI-style text, Rope3D (calib + denorm),
// and one test per malformed-input class (the message names the file and the problem).
#include <catch.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "engine/check.h"
#include "pro3d/models/data/camera.h"
#include "pro3d/models/data/mat_f32.h"

using namespace p3d;

namespace {

const std::string kDir = "tests/data/calib/";

std::string tmp_file(const std::string& name, const std::string& text) {
    std::filesystem::path d = std::filesystem::temp_directory_path() / "p3d_test_bevgeom_camera";
    std::filesystem::create_directories(d);
    std::string p = (d / name).string();
    std::ofstream(p) << text;
    return p;
}

std::string slurp(const std::string& p) {
    std::ifstream f(p);
    return std::string(std::istreambuf_iterator<char>(f), {});
}

// Asserts that `fn` throws InputError whose message contains every fragment.
template <class F>
void expect_input_error(F&& fn, std::initializer_list<std::string> parts) {
    try {
        fn();
        FAIL("no InputError thrown");
    } catch (const InputError& e) {
        std::string m = e.what();
        INFO("message: " << m);
        for (const std::string& p : parts) CHECK(m.find(p) != std::string::npos);
        CHECK(m.find('\n') == std::string::npos);
    }
}

double max_abs_diff(const Mat4& a, const Mat4& b) {
    double m = 0;
    for (int i = 0; i < 16; ++i) m = std::max(m, std::fabs(a[i] - b[i]));
    return m;
}

}  // namespace

TEST_CASE("DAIR calibration: model members follow BEVHeight's rules", "[io]") {
    CameraModel c = read_dair_camera(kDir + "dair_intrinsic.json", kDir + "dair_l2c.json");
    CHECK(c.K[0] == Approx(2183.375));
    CHECK(c.K[5] == Approx(567.568));
    // the test camera sits 6.2 m above the ego plane z = 0 (tests/data/calib was built that way);
    // the plane goes through BEVHeight's float32 sensor2ego round trip (next test), so to ~1e-7
    CHECK(c.denorm[3] == Approx(6.2).margin(1e-6));
    CHECK(c.ref_height == Approx(6.2).margin(1e-6));
    // denorm[:3] = ego up axis in camera coordinates = third column of R_l2c
    CHECK(c.denorm[0] == Approx(c.lidar2cam[2]).margin(1e-6));
    CHECK(c.denorm[1] == Approx(c.lidar2cam[6]).margin(1e-6));
    CHECK(c.denorm[2] == Approx(c.lidar2cam[10]).margin(1e-6));
    CHECK(max_abs_diff(mat4_mul(c.cam2lidar, c.lidar2cam), mat4_identity()) < 1e-12);
    // R_v maps the down normal onto +y
    Vec3 d = mat3_apply(c.sensor2virtual, c.down_normal());
    CHECK(d[0] == Approx(0).margin(1e-12));
    CHECK(d[1] == Approx(1).margin(1e-12));
    CHECK(d[2] == Approx(0).margin(1e-12));
    // the camera centre in ego coordinates is (0.5, -0.3, 6.2)
    Vec3 o = mat4_apply_point(c.cam2lidar, {0, 0, 0});
    CHECK(o[0] == Approx(0.5).margin(1e-9));
    CHECK(o[1] == Approx(-0.3).margin(1e-9));
    CHECK(o[2] == Approx(6.2).margin(1e-9));
}

// Expected values: the reference (reference/p3d_ref/bev_geom.py camera_mats: float32
// sensor2ego, torch.inverse in float32, get_denorm in float64) on these files, printed with 17
// digits. synroad_*_far: the camera of SynRoad frame 500002 (scripts/demo.sh), whose plane from the
// float64 extrinsics is 7.5e-6 m off the reference's and put a far frustum point into another
// voxel cell (test_bevgeom_geometry "a far frustum point on a voxel border").
TEST_CASE("DAIR ground plane: the reference's float32 round trip, to the last digits", "[io]") {
    struct Case {
        const char* intr;
        const char* l2c;
        double denorm[4];
        float ref_h;
    } cases[] = {{"dair_intrinsic.json", "dair_l2c.json",
                  {1.0678070825335722e-09, -0.98162718371228563, -0.19080899401518456, 6.1999999732273405}, 6.19999981f},
                 {"synroad_intrinsic_far.json", "synroad_l2c_far.json",
                  {0.0085812662748157697, -0.89885100906437965, -0.43817031548596175, 7.9403112049982454}, 7.94031143f}};
    for (const Case& k : cases) {
        INFO(k.l2c);
        CameraModel c = read_dair_camera(kDir + k.intr, kDir + k.l2c);
        for (int i = 0; i < 4; ++i) CHECK(c.denorm[i] == Approx(k.denorm[i]).margin(1e-12));
        CHECK((float)c.ref_height == k.ref_h);
    }
}

TEST_CASE("mat4_inverse_f32_torch: torch.inverse of a float32 sensor2ego, bit for bit", "[io]") {
    // sensor2ego (float32) of synroad_l2c_far.json and torch 1.13's inverse of it (reference values)
    const float s2e[16] = {0.00661619147f, -0.438126355f, 0.898889065f,  -0.95492655f, -0.999941289f, -0.0106126377f,
                           0.00218728534f, -0.470563293f, 0.00858127698f, -0.898850739f, -0.43817085f, 7.94031811f,
                           0.f,            0.f,           0.f,            1.f};
    const float inv[16] = {0.00661616772f, -0.99994123f,   0.00858126581f, -0.532355666f,
                           -0.438125819f,  -0.0106126247f, -0.898849964f,  6.71378279f,
                           0.898889303f,   0.00218729209f, -0.438170463f,  4.33861542f,
                           8.94069672e-08f, 9.31322575e-10f, 2.98023224e-08f, 1.f};
    Mat4 a;
    for (int i = 0; i < 16; ++i) a[i] = s2e[i];
    const Mat4 r = mat4_inverse_f32_torch(a);
    for (int i = 0; i < 16; ++i) {
        INFO("element " << i);
        CHECK((float)r[i] == inv[i]);
    }
    // the float64 inverse differs in the last digits (what the engine used before)
    const Mat4 d = mat4_inverse(a);
    int differ = 0;
    for (int i = 0; i < 16; ++i) differ += (float)d[i] != inv[i];
    CHECK(differ > 0);
}

TEST_CASE("DAIR calibration: numbers as strings inside 'transform' read the same", "[io]") {
    CameraModel a = read_dair_camera(kDir + "dair_intrinsic.json", kDir + "dair_l2c.json");
    CameraModel b = load_camera(kDir + "dair_intrinsic.json," + kDir + "dair_l2c_strings.json", CalibFormat::dair);
    CHECK(max_abs_diff(a.lidar2cam, b.lidar2cam) < 1e-12);
}

TEST_CASE("KITTI-style calibration equals the DAIR JSON it was converted from", "[io]") {
    CameraModel a = read_dair_camera(kDir + "dair_intrinsic.json", kDir + "dair_l2c.json");
    CameraModel k = load_camera(kDir + "kitti_calib.txt", CalibFormat::kitti);
    CHECK(max_abs_diff(a.lidar2cam, k.lidar2cam) < 1e-9);
    CHECK(k.ref_height == Approx(a.ref_height).epsilon(1e-9));
    for (int i = 0; i < 9; ++i) CHECK(k.K[i] == Approx(a.K[i]).margin(1e-9));
}

TEST_CASE("KITTI P2 with a translation column is folded into the extrinsics", "[io]") {
    // P2 = K [I | t0] with t0 = (0.06, 0, 0): the camera is 6 cm to the right of the rectified frame
    std::string text = slurp(kDir + "kitti_calib.txt");
    CameraModel a = load_camera(kDir + "kitti_calib.txt", CalibFormat::kitti);
    const double tx = 0.06 * a.K[0];
    char p2[512];
    std::snprintf(p2, sizeof p2, "P2: %.12e 0 %.12e %.12e 0 %.12e %.12e 0 0 0 1 0", a.K[0], a.K[2], tx, a.K[4], a.K[5]);
    std::string lines;
    std::string::size_type b = 0;
    while (b < text.size()) {
        auto e = text.find('\n', b);
        std::string ln = text.substr(b, e == std::string::npos ? std::string::npos : e - b);
        lines += (ln.rfind("P2:", 0) == 0 ? std::string(p2) : ln) + "\n";
        if (e == std::string::npos) break;
        b = e + 1;
    }
    CameraModel k = read_kitti_camera(tmp_file("kitti_p2t.txt", lines));
    Vec3 pa = mat4_apply_point(a.lidar2cam, {20, 3, -1}), pk = mat4_apply_point(k.lidar2cam, {20, 3, -1});
    CHECK(pk[0] - pa[0] == Approx(0.06).margin(1e-9));
    CHECK(pk[1] == Approx(pa[1]).margin(1e-9));
}

TEST_CASE("Rope3D calibration: ego frame synthesised from the ground plane", "[io]") {
    CameraModel c = load_camera(kDir + "rope3d_calib.txt," + kDir + "rope3d_denorm.txt", CalibFormat::rope3d);
    // sibling form: calib/NAME.txt + ../denorm/NAME.txt
    std::filesystem::path root = std::filesystem::temp_directory_path() / "p3d_rope3d_tree";
    std::filesystem::create_directories(root / "calib");
    std::filesystem::create_directories(root / "denorm");
    std::filesystem::copy_file(kDir + "rope3d_calib.txt", root / "calib" / "f.txt",
                               std::filesystem::copy_options::overwrite_existing);
    std::filesystem::copy_file(kDir + "rope3d_denorm.txt", root / "denorm" / "f.txt",
                               std::filesystem::copy_options::overwrite_existing);
    CameraModel s = load_camera((root / "calib" / "f.txt").string(), CalibFormat::rope3d);
    CHECK(max_abs_diff(c.lidar2cam, s.lidar2cam) < 1e-15);
    const double n = std::sqrt(0.0109 * 0.0109 + 0.9771 * 0.9771 + 0.2124 * 0.2124);
    CHECK(c.ref_height == Approx(7.0044 / n).epsilon(1e-12));
    // camera at (0, 0, h) in the ego frame; ego z = 0 is the ground plane
    Vec3 o = mat4_apply_point(c.cam2lidar, {0, 0, 0});
    CHECK(o[0] == Approx(0).margin(1e-9));
    CHECK(o[1] == Approx(0).margin(1e-9));
    CHECK(o[2] == Approx(c.ref_height).epsilon(1e-12));
    // a camera-frame point on the plane maps to ego z = 0, and in front of the camera to ego x > 0
    Vec3 down = c.down_normal();
    Vec3 r = mat3_apply(mat3_inverse(c.K), {960, 900, 1});
    double lam = c.ref_height / (down[0] * r[0] + down[1] * r[1] + down[2] * r[2]);
    Vec3 g = mat4_apply_point(c.cam2lidar, {lam * r[0], lam * r[1], lam * r[2]});
    CHECK(g[2] == Approx(0).margin(1e-9));
    CHECK(g[0] > 5);
}

TEST_CASE("calibration errors: missing file or key", "[io]") {
    expect_input_error([] { read_dair_camera(kDir + "nope.json", kDir + "dair_l2c.json"); }, {"nope.json", "not found"});
    std::string f = tmp_file("nokey.json", R"({"cam_D": [0, 0, 0, 0, 0]})");
    expect_input_error([&] { read_dair_camera(f, kDir + "dair_l2c.json"); }, {"nokey.json", "missing key 'cam_K'"});
    std::string g = tmp_file("notrans.json", R"({"rotation": [[1,0,0],[0,1,0],[0,0,1]]})");
    expect_input_error([&] { read_dair_camera(kDir + "dair_intrinsic.json", g); }, {"notrans.json", "'translation'"});
    expect_input_error([] { load_camera(kDir + "rope3d_calib.txt", CalibFormat::rope3d); }, {"denorm", "not found"});
    std::string k = tmp_file("k_noP2.txt", "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr_velo_to_cam: 1 0 0 0 0 1 0 0 0 0 1 0\n");
    expect_input_error([&] { read_kitti_camera(k); }, {"k_noP2.txt", "missing 'P2:'"});
    expect_input_error([] { load_camera("a.json,b.json,c.json", CalibFormat::dair); }, {"--calib", "FILE,FILE"});
    expect_input_error([] { parse_calib_format("nuscenes"); }, {"--format", "nuscenes"});
}

TEST_CASE("calibration errors: wrong matrix size, bad JSON, non-numeric, non-finite", "[io]") {
    std::string f = tmp_file("k8.json", R"({"cam_K": [1, 0, 0, 0, 1, 0, 0, 0]})");
    expect_input_error([&] { read_dair_camera(f, kDir + "dair_l2c.json"); }, {"k8.json", "3x3", "got 8"});
    std::string t = tmp_file("t2.json", R"({"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [[1],[2]]})");
    expect_input_error([&] { read_dair_camera(kDir + "dair_intrinsic.json", t); }, {"t2.json", "3x1"});
    std::string j = tmp_file("bad.json", R"({"cam_K": [1, 0, )");
    expect_input_error([&] { read_dair_camera(j, kDir + "dair_l2c.json"); }, {"bad.json", "invalid JSON"});
    std::string s = tmp_file("str.json", R"({"cam_K": ["2000", "0", "960", "0", "x2000", "540", "0", "0", "1"]})");
    expect_input_error([&] { read_dair_camera(s, kDir + "dair_l2c.json"); }, {"str.json", "non-numeric"});
    std::string n = tmp_file("nan.json", R"({"cam_K": [2000, 0, 960, 0, "nan", 540, 0, 0, 1]})");
    expect_input_error([&] { read_dair_camera(n, kDir + "dair_l2c.json"); }, {"nan.json", "non-finite"});
    std::string p = tmp_file("p2short.txt", "P2: 1 2 3\nTr_velo_to_cam: 1 0 0 0 0 1 0 0 0 0 1 0\n");
    expect_input_error([&] { read_kitti_camera(p); }, {"p2short.txt", "'P2' must be 3x4", "got 3"});
    std::string q = tmp_file("p2inf.txt", "P2: 2000 0 960 0 0 inf 540 0 0 0 1 0\n");
    expect_input_error([&] { read_rope3d_camera(q, kDir + "rope3d_denorm.txt"); }, {"p2inf.txt", "non-finite"});
    std::string d = tmp_file("denorm3.txt", "0 -1 0\n");
    expect_input_error([&] { read_rope3d_camera(kDir + "rope3d_calib.txt", d); }, {"denorm3.txt", "4 numbers", "got 3"});
}

TEST_CASE("calibration errors: singular intrinsics, non-rotation, zero normal", "[io]") {
    std::string f = tmp_file("k0.json", R"({"cam_K": [0, 0, 960, 0, 2000, 540, 0, 0, 1]})");
    expect_input_error([&] { read_dair_camera(f, kDir + "dair_l2c.json"); }, {"k0.json", "singular intrinsics"});
    std::string g = tmp_file("rot.json", R"({"rotation": [[2,0,0],[0,1,0],[0,0,1]], "translation": [[0],[6],[0]]})");
    expect_input_error([&] { read_dair_camera(kDir + "dair_intrinsic.json", g); }, {"rot.json", "not a rotation"});
    std::string z = tmp_file("zero.txt", "0 0 0 7\n");
    expect_input_error([&] { read_rope3d_camera(kDir + "rope3d_calib.txt", z); }, {"zero.txt", "normal is zero"});
}

TEST_CASE("calibration errors: a ground plane the camera does not look at", "[io]") {
    // camera below the plane (negative height)
    std::string a = tmp_file("below.txt", "-0.0109 -0.9771 -0.2124 -7.0044\n");
    expect_input_error([&] { read_rope3d_camera(kDir + "rope3d_calib.txt", a); }, {"below.txt", "does not look at"});
    // normal pointing down in camera coordinates: the plane is "above" the image
    std::string b = tmp_file("flipped.txt", "0.0 0.2 0.98 7.0\n");
    expect_input_error([&] { read_rope3d_camera(kDir + "rope3d_calib.txt", b); }, {"flipped.txt", "does not look at"});
    // DAIR: camera 6 m above the ego plane but looking straight up (ego z = camera z): only sky
    std::string c = tmp_file("up.json", R"({"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [[0],[0],[-6]]})");
    expect_input_error([&] { read_dair_camera(kDir + "dair_intrinsic.json", c); }, {"up.json", "does not look at"});
}
