#pragma once
// CenterPoint box decoding of BEVHeight's CenterHead outputs (docs/bevheight-io.md, section 5;
// mmdet3d v0.18.1 CenterPointBBoxCoder + CenterHead.get_bboxes with nms_type 'circle'):
//   heat = sigmoid(heatmap); top-K per class over H*W, then top-K over classes; gather reg,
//   height, dim, rot, vel; x = (col + reg0) * osf * vx + pc_x, y = (row + reg1) * osf * vy + pc_y,
//   z = height, dims = exp(dim), yaw = atan2(rot0, rot1); keep score > thr and centre inside
//   post_center_range (inclusive); circle NMS per task (squared distance <= min_radius[t]),
//   keep post_max_size; merge tasks in order, labels += class offset, z -> z - dz / 2.
// Per-frame path: a BoxDecoder owns its scratch; after the first frame it does not allocate.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/tensor.h"

namespace p3d {

// One task head's outputs, each [B, k, H, W]: reg 2, height 1, dim 3, rot 2 (sin, cos), vel 2
// (may be undefined), heatmap n_cls (logits).
struct TaskHeadOutputs {
    Tensor reg, height, dim, rot, vel, heatmap;
};

struct DecodeConfig {
    std::array<double, 2> pc_range_xy{0.0, -51.2};
    std::array<double, 2> voxel_size{0.1, 0.1};
    int out_size_factor = 4;
    int max_num = 500;            // K (clamped to H*W)
    float score_threshold = 0.1f;  // strict >
    std::array<double, 6> post_center_range{0.0, -61.2, -10.0, 122.4, 61.2, 10.0};
    std::vector<float> min_radius{4.f, 12.f, 10.f, 1.f, 0.85f, 0.175f};  // squared metres, per task
    int post_max_size = 83;
    std::vector<int> task_classes{1, 2, 2, 1, 2, 2};  // n_cls per task; labels are global
    bool norm_bbox = true;         // dims = exp(dim)
    // nuScenes-style names of the global labels (BEVHeight's CLASSES)
    std::vector<std::string> class_names{"car", "truck", "construction_vehicle", "bus", "trailer",
                                         "barrier", "motorcycle", "bicycle", "pedestrian", "traffic_cone"};

    // Keys as the member names (all optional). Validated; errors name `where`.
    static DecodeConfig from_json(const nlohmann::json& j, const std::string& where);
    nlohmann::json to_json() const;
    void validate(const std::string& where) const;
};

// A decoded box in the ego (virtual LiDAR) frame. BEVHeight's box semantics (docs/bevheight-io.md): dx = box[3] is
// the physical WIDTH, dy = box[4] the physical LENGTH (along yaw), dz the height.
struct Box3D {
    float x = 0, y = 0, z = 0;     // centre x, y; z = gravity centre before the merge, BOTTOM after
    float dx = 0, dy = 0, dz = 0;
    float yaw = 0, vx = 0, vy = 0;
    float score = 0;
    int label = 0;                  // global class index
};

class BoxDecoder {
  public:
    explicit BoxDecoder(const DecodeConfig& cfg);
    const DecodeConfig& config() const { return cfg_; }
    // Candidates of one task and batch item after the score/range filter, sorted by descending
    // score, z = gravity centre, label local to the task.
    void decode_task(const TaskHeadOutputs& t, int task, int b, std::vector<Box3D>& out);
    // The full post-processing of one batch item: decode + circle NMS per task, merge, z bottom.
    void decode(const std::vector<TaskHeadOutputs>& tasks, int b, std::vector<Box3D>& out);

  private:
    DecodeConfig cfg_;
    std::vector<float> score_;         // [n_cls * H * W] sigmoid scores
    std::vector<int32_t> idx_, cand_;  // top-k scratch
    std::vector<Box3D> task_boxes_;
    std::vector<float> nms_x_, nms_y_, nms_s_;
    std::vector<int32_t> order_, keep_;
    std::vector<uint8_t> suppressed_;
};

}  // namespace p3d
