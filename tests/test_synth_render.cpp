// SynRoad: determinism, labels measured from the render, file round trips, GT-vs-GT eval.
#include <catch.hpp>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "engine/check.h"
#include "engine/parallel.h"
#include "pro3d/models/data/camera.h"
#include "pro3d/models/data/labels.h"
#include "pro3d/tools/eval/eval_io.h"
#include "pro3d/tools/synth/frame.h"
#include "pro3d/tools/synth/synth.h"

using namespace p3d;
using namespace p3d::synth;
namespace fs = std::filesystem;

namespace {

fs::path temp_dir(const std::string& name) {
    const char* b = std::getenv("P3D_BINARY_DIR");
    fs::path p = fs::path(b ? b : fs::temp_directory_path().string()) / ("synth_test_" + name);
    fs::remove_all(p);
    return p;
}

std::string slurp(const fs::path& p) {
    std::ifstream f(p, std::ios::binary);
    std::ostringstream os;
    os << f.rdbuf();
    return os.str();
}

// Clipped bounding box of the projected 8 corners, computed here from the camera.
std::array<double, 4> projected_box(const SynCam& c, const DairObject& d) {
    double u0 = 1e30, v0 = 1e30, u1 = -1e30, v1 = -1e30;
    for (int i = 0; i < 8; ++i) {
        double lx = (i & 1 ? 0.5 : -0.5) * d.l, ly = (i & 2 ? 0.5 : -0.5) * d.w, lz = (i & 4 ? 0.5 : -0.5) * d.h;
        V3 p{d.x + std::cos(d.rotation) * lx - std::sin(d.rotation) * ly,
             d.y + std::sin(d.rotation) * lx + std::cos(d.rotation) * ly, d.z + lz};
        V3 q = c.to_cam(p);
        double u = c.fx * q.x / q.z + c.cx, v = c.fy * q.y / q.z + c.cy;
        u0 = std::min(u0, u), u1 = std::max(u1, u), v0 = std::min(v0, v), v1 = std::max(v1, v);
    }
    return {std::max(0.0, u0), std::max(0.0, v0), std::min<double>(c.W, u1), std::min<double>(c.H, v1)};
}

}  // namespace

TEST_CASE("synth: same seed -> identical render and labels, other seed differs", "[synth]") {
    CameraScene a = make_camera_scene(5, 0, 320, 180), b = make_camera_scene(5, 0, 320, 180);
    CHECK(a.bg_day == b.bg_day);
    CHECK(a.bg_night == b.bg_night);
    FrameBuffers fa, fb;
    FrameRender ra = render_frame(a, 99, false, fa), rb = render_frame(b, 99, false, fb);
    sensor_effects(a, 7, false, fa);
    sensor_effects(b, 7, false, fb);
    CHECK(fa.bgr == fb.bgr);
    REQUIRE(ra.labels.size() == rb.labels.size());
    for (size_t i = 0; i < ra.labels.size(); ++i) {
        CHECK(ra.labels[i].x == rb.labels[i].x);
        CHECK(ra.labels[i].box2d == rb.labels[i].box2d);
    }
    FrameBuffers fc;
    render_frame(a, 100, false, fc);
    CHECK(fc.bgr != fa.bgr);
    CameraScene c = make_camera_scene(6, 0, 320, 180);
    CHECK(c.bg_day != a.bg_day);
}

TEST_CASE("synth: 2D boxes, truncation and occlusion agree with the render", "[synth]") {
    int checked = 0, occluded = 0, truncated = 0;
    for (int cam = 0; cam < 2; ++cam) {
        CameraScene S = make_camera_scene(21, cam, 640, 360);
        for (uint64_t seed = 1; seed <= 3; ++seed) {
            FrameBuffers fb;
            FrameRender r = render_frame(S, seed, seed == 2, fb);
            // Visible pixels counted here from the id buffer.
            std::vector<long> vis(r.objects.size(), 0);
            for (uint16_t id : fb.id)
                if (id) vis[id - 1]++;
            std::vector<uint16_t> ids = fb.id;
            for (size_t k = 0; k < r.labels.size(); ++k) {
                const DairObject& d = r.labels[k];
                const int oi = r.label_object[k];
                ObjectStats alone = silhouette_stats(S, r.objects[oi], fb);
                CHECK(vis[oi] == r.stats[oi].visible);
                CHECK(vis[oi] <= alone.in_image);
                // occluded_state rule of docs/synroad.md: hidden fraction <= 5 % -> 0, <= 50 % -> 1, else 2.
                double hidden = 1.0 - (double)vis[oi] / (double)alone.in_image;
                int want = hidden <= 0.05 ? 0 : hidden <= 0.5 ? 1 : 2;
                CHECK(d.occluded_state == want);
                occluded += d.occluded_state > 0;
                // The 2D box lies inside the clipped projection of the 3D box (1 px slack) ...
                auto p = projected_box(S.cam, d);
                CHECK(d.box2d[0] >= std::floor(p[0]) - 1);
                CHECK(d.box2d[1] >= std::floor(p[1]) - 1);
                CHECK(d.box2d[2] <= std::ceil(p[2]) + 1);
                CHECK(d.box2d[3] <= std::ceil(p[3]) + 1);
                // ... and its height matches (objects fill their boxes vertically within 25 %).
                if (d.truncated_state == 0 && p[3] - p[1] > 20)
                    CHECK((d.box2d[3] - d.box2d[1]) / (p[3] - p[1]) > 0.75);
                // Truncation: 0 -> the box is inside the image; 1 -> it reaches the left/right edge.
                if (d.truncated_state == 0) {
                    CHECK(alone.in_image == alone.total);
                } else {
                    truncated++;
                    CHECK(alone.in_image < alone.total);
                    if (d.truncated_state == 1) CHECK((d.box2d[0] == 0 || d.box2d[2] == S.cam.W));
                    if (d.truncated_state == 2) CHECK((d.box2d[1] == 0 || d.box2d[3] == S.cam.H));
                }
                checked++;
            }
            // Pixels of the id buffer belong to the objects that were drawn.
            uint16_t max_id = 0;
            for (uint16_t id : ids) max_id = std::max(max_id, id);
            CHECK(max_id <= r.objects.size());
        }
    }
    CHECK(checked > 30);
    CHECK(occluded > 0);
    CHECK(truncated > 0);
}

TEST_CASE("synth: dataset files round-trip through the readers; thread count does not matter", "[synth]") {
    fs::path d1 = temp_dir("rt1"), d2 = temp_dir("rt2");
    SynthOptions o;
    o.out = d1.string();
    o.cameras = 2, o.frames = 4, o.seed = 3, o.width = 320, o.height = 180, o.night = 0.5, o.progress = false;
    set_num_threads(1);
    run_synth(o);
    o.out = d2.string();
    set_num_threads(2);
    run_synth(o);
    for (const auto& e : fs::recursive_directory_iterator(d1)) {
        if (!e.is_regular_file()) continue;
        fs::path rel = fs::relative(e.path(), d1);
        INFO(rel.string());
        CHECK(slurp(e.path()) == slurp(d2 / rel));
    }
    Split s = read_split((d1 / "single-infrastructure-split-data.json").string());
    CHECK(s.train.size() + s.val.size() == 4);
    for (int i = 0; i < 4; ++i) {
        char id[8];
        std::snprintf(id, sizeof id, "%06d", i);
        auto dair = read_dair_label((d1 / "label" / "camera" / (std::string(id) + ".json")).string());
        auto kitti = read_kitti_label((d1 / "kitti" / "training" / "label_2" / (std::string(id) + ".txt")).string());
        CameraModel cam = read_dair_camera((d1 / "calib" / "camera_intrinsic" / (std::string(id) + ".json")).string(),
                                           (d1 / "calib" / "virtuallidar_to_camera" / (std::string(id) + ".json")).string());
        CameraScene S = make_camera_scene(3, i % 2, 320, 180);
        CHECK(cam.K[0] == Approx(S.cam.fx).epsilon(1e-12));
        CHECK(cam.K[5] == Approx(S.cam.cy).epsilon(1e-12));
        CHECK(cam.lidar2cam[3] == Approx(S.cam.t[0]).epsilon(1e-12));
        auto conv = dair_to_kitti(dair, lidar2cam_from_mat4(cam.lidar2cam));
        REQUIRE(conv.size() == kitti.size());
        for (size_t k = 0; k < conv.size(); ++k) {
            CHECK(conv[k].type == kitti[k].type);
            CHECK(conv[k].x == Approx(kitti[k].x).margin(1e-9));
            CHECK(conv[k].z == Approx(kitti[k].z).margin(1e-9));
            CHECK(conv[k].ry == Approx(kitti[k].ry).margin(1e-9));
            CHECK(conv[k].alpha == Approx(kitti[k].alpha).margin(1e-9));
            CHECK(conv[k].box2d == kitti[k].box2d);
            // Bottom centre in the camera: lies on the ground plane a x + b y + c z + d = 0.
            double g = cam.denorm[0] * kitti[k].x + cam.denorm[1] * kitti[k].y + cam.denorm[2] * kitti[k].z + cam.denorm[3];
            CHECK(std::fabs(g) < 1e-5);
        }
    }
    CHECK(fs::exists(d1 / "background" / "cam00_day.png"));
    CHECK(fs::exists(d1 / "background" / "cam01_night.png"));
    CHECK(fs::exists(d1 / "kitti" / "training" / "denorm" / "000003.txt"));
    CHECK_THROWS_AS(run_synth([] { SynthOptions b; b.out = "x"; b.cameras = 0; return b; }()), InputError);
    fs::remove_all(d1);
    fs::remove_all(d2);
}

TEST_CASE("synth + eval: GT against itself scores every GT (100 AP once n_valid >= 41)", "[synth][eval]") {
    fs::path d = temp_dir("gtgt");
    SynthOptions o;
    o.out = d.string();
    o.cameras = 2, o.frames = 24, o.seed = 9, o.width = 960, o.height = 540, o.progress = false;
    run_synth(o);
    std::string kind;
    auto frames = eval::load_eval_frames(d.string(), (d / "kitti" / "training" / "label_2").string(), &kind);
    CHECK(kind == "dair");
    auto frames_k = eval::load_eval_frames((d / "kitti").string(), (d / "kitti" / "training" / "label_2").string(), &kind);
    CHECK(kind == "kitti");
    REQUIRE(frames.size() == frames_k.size());
    eval::KittiResult r = eval::kitti_eval(frames), rk = eval::kitti_eval(frames_k);
    int hundred = 0;
    for (size_t c = 0; c < r.classes.size(); ++c)
        for (int m = 0; m < 3; ++m)
            for (int s = 0; s < 2; ++s)
                for (int df = 0; df < 3; ++df) {
                    const eval::Curve& cv = r.at(c, (eval::Metric)m, (eval::Set)s, df);
                    // All n valid GT are TPs: min(n, 41) thresholds with precision 1, slot 0 skipped.
                    double want = cv.n_valid_gt == 0 ? 0.0 : 100.0 * std::min(cv.n_valid_gt - 1, 40) / 40.0;
                    CHECK(cv.ap == Approx(want));
                    CHECK(rk.at(c, (eval::Metric)m, (eval::Set)s, df).ap == Approx(cv.ap));
                    hundred += cv.ap == Approx(100.0);
                }
    CHECK(hundred >= 6);  // Car has > 41 valid boxes at every level in 24 frames
    fs::remove_all(d);
}
