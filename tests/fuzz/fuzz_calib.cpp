// Calibration readers: DAIR-V2X-I JSON pair, KITTI text (with and without a ground-plane file),
// Rope3D text + denorm. Input: one selector byte, then two texts split at the first NUL byte.
// An accepted camera must be finite and look at its ground plane.
#include <cmath>

#include "engine/check.h"
#include "pro3d/models/data/camera.h"
#include "tests/fuzz/fuzz_util.h"

using namespace p3d;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    if (size < 1) return 0;
    const auto [a, b] = fuzz::split2(data + 1, size - 1);
    try {
        CameraModel c;
        switch (data[0] % 4) {
            case 0: c = parse_dair_camera(a, "intr.json", b, "l2c.json"); break;
            case 1: c = parse_kitti_camera(a, "calib.txt", nullptr, ""); break;
            case 2: c = parse_kitti_camera(a, "calib.txt", &b, "denorm.txt"); break;
            default: c = parse_rope3d_camera(a, "calib.txt", b, "denorm.txt"); break;
        }
        for (double v : c.K) fuzz::check(std::isfinite(v), "finite K");
        for (double v : c.cam2lidar) fuzz::check(std::isfinite(v), "finite cam2lidar");
        for (double v : c.denorm) fuzz::check(std::isfinite(v), "finite ground plane");
        fuzz::check(c.denorm[3] > 0, "camera above the ground plane");
        double u = 0, v = 0;
        (void)c.project({0.0, 0.0, 10.0}, u, v);
    } catch (const InputError&) {
    }
    try {
        (void)parse_denorm(std::string(reinterpret_cast<const char*>(data), size), "denorm.txt");
    } catch (const InputError&) {
    }
    return 0;
}
