#pragma once
// The public-API test case written by tests/bevgeom/make_api_case.py (ctest fixture api_case,
// directory $P3D_API_CASE or $P3D_BINARY_DIR/api_case): tiny Pro3D weights, three frames with
// their prompts, a scene prior and a DAIR calibration, decoded once; and a byte-exact digest of a
// pro3d::Result (every field but the timing) to compare runs.
#include <catch.hpp>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "pro3d/api/pro3d.h"

namespace api_test {

inline std::string case_dir() {
    if (const char* d = std::getenv("P3D_API_CASE")) return d;
    const char* b = std::getenv("P3D_BINARY_DIR");
    return std::string(b ? b : "build") + "/api_case";
}

inline cv::Mat read_png(const std::string& path) {
    cv::Mat m = cv::imread(path, cv::IMREAD_COLOR);
    INFO("reading " << path << " (run the ctest fixture api_case_setup, or set P3D_API_CASE)");
    REQUIRE(!m.empty());
    return m;
}

inline pro3d::Image image_of(const cv::Mat& m) {
    return {m.data, m.cols, m.rows, m.step[0], pro3d::PixelFormat::bgr};
}

// Frames 0..2 of the case with their prompts (read through the detector's prompt classes).
struct Case {
    std::string dir = case_dir();
    std::vector<cv::Mat> frames;
    cv::Mat prior;
    std::vector<std::vector<pro3d::Box2D>> prompts;
    pro3d::Calibration cal;

    explicit Case(const pro3d::Detector& det) {
        REQUIRE(std::filesystem::exists(dir + "/tiny_joint.safetensors"));
        for (int i = 0; i < 3; ++i) {
            frames.push_back(read_png(dir + "/frame" + std::to_string(i) + ".png"));
            prompts.push_back(det.read_prompts(dir + "/prompts" + std::to_string(i) + ".json", frames.back().cols,
                                               frames.back().rows));
        }
        prior = read_png(dir + "/prior.png");
        cal = pro3d::Calibration::load(dir + "/intr.json," + dir + "/l2c.json", pro3d::CalibFormat::dair);
    }
    std::string weights(const std::string& stem) const { return dir + "/" + stem + ".safetensors"; }
};

// Everything a Result carries except the timing, as bytes (floats bit for bit).
inline std::string digest(const pro3d::Result& r) {
    std::string s;
    auto put = [&](const void* p, size_t n) { s.append(static_cast<const char*>(p), n); };
    auto pod = [&](const auto& v) { put(&v, sizeof v); };
    pod(r.boxes.size());
    for (const pro3d::Box3D& b : r.boxes) {
        for (float v : {b.x, b.y, b.z, b.w, b.l, b.h, b.yaw, b.score, b.iou_2d}) pod(v);
        pod(b.class_index);
        pod(b.prompt);
        pod(b.unsupported);
        s += b.label;
        s += '\0';
        for (double v : {b.camera.x, b.camera.y, b.camera.z, b.camera.h, b.camera.w, b.camera.l, b.camera.ry,
                         b.camera.alpha})
            pod(v);
        put(b.camera.box2d, sizeof b.camera.box2d);
    }
    pod(r.detections2d.size());
    for (const pro3d::Box2D& d : r.detections2d)
        for (float v : {d.x0, d.y0, d.x1, d.y1, (float)d.class_id, d.score}) pod(v);
    pod(r.unlifted.size());
    for (int u : r.unlifted) pod(u);
    pod(r.num_decoded);
    pod(r.prompted);
    pod(r.drift_px);
    pod(r.drift_warning);
    return s;
}

}  // namespace api_test
