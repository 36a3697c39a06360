#pragma once
// The frustum plan and camera vector of a fixed roadside camera, rebuilt only when the
// calibration changes (shared by the BEVHeight and Pro3D frame pipelines).
#include <array>

#include "engine/tensor.h"
#include "pro3d/models/bev/geometry.h"
#include "pro3d/models/bev/preprocess.h"
#include "pro3d/models/bev/voxel_pool.h"
#include "pro3d/models/data/camera.h"

namespace p3d {

struct PlanCache {
    FrustumPlan plan;
    Tensor cam_vec = Tensor::empty({1, 27});  // camera_mlp_input
    bool valid = false;
    Mat3 K{};
    Mat4 l2c{};
    std::array<double, 4> denorm{};
    // Returns true when it rebuilt the plan for `cam`.
    bool update(const CameraModel& cam, const ImageAug& aug, const BevGridConfig& grid) {
        if (valid && cam.K == K && cam.lidar2cam == l2c && cam.denorm == denorm) return false;
        const Mat4 bda = mat4_identity();
        plan = build_frustum_plan(cam, aug.ida, bda, grid);
        std::array<float, 27> v = camera_mlp_input(cam, aug.ida, bda);
        std::copy(v.begin(), v.end(), cam_vec.data());
        K = cam.K, l2c = cam.lidar2cam, denorm = cam.denorm;
        valid = true;
        return true;
    }
};

}  // namespace p3d
