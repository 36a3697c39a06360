#pragma once
// The baseline "proj. w/ class prior" (docs/pro3d.md "Baseline: proj. w/ class prior"): every 2D
// prompt is lifted to a 3D box through the ground plane with a per-class size and yaw prior; no
// network, no weights.
//   1. pixel q = (u, v) = ((x0 + x1) / 2, y1), the 2D box's bottom centre (original pixels);
//   2. ray r = K^-1 [u v 1]^T (camera frame); ground plane n.X + d = 0 (CameraModel::denorm, n up,
//      d the camera height): t = -d / (n.r); a ray with n.r >= 0 (at or above the horizon), t not
//      finite or the ground point G = t r farther than max_range (horizontal distance) is rejected:
//      the prompt is listed as unlifted;
//   3. G and the camera centre go to the ego frame (CameraModel::cam2lidar); the horizontal
//      viewing direction e = normalise((G - C).xy) (ego xy plane);
//   4. the class prior gives w (across the heading), l (along it), h and the heading yaw (a fixed
//      ego yaw, or "facing the camera": yaw = atan2(e.y, e.x));
//   5. the point G is the middle of the box's visible bottom edge: the footprint's centre is G
//      moved away from the camera along e by the footprint's half extent along e,
//      s = l/2 |cos(yaw - phi)| + w/2 |sin(yaw - phi)| with phi = atan2(e.y, e.x) (the support
//      distance of the l x w rectangle in direction e), i.e. centre = G + s e; bottom z = G.z.
// Output: Box3D rows (bottom centre, dx = w, dy = l, dz = h, score = the prompt's, label = the
// prompt's group label as Pro3D's heads number them, Pro3DConfig::group_labels) exported and
// linked exactly as Pro3DDetector's per-prompt mode (each box is its prompt's).
#include <array>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "pro3d/models/bev/export_labels.h"
#include "pro3d/models/pro3d/config.h"
#include "pro3d/models/pro3d/detector.h"
#include "pro3d/models/pro3d/prompts.h"

namespace p3d {

enum class YawPrior { fixed, facing_camera };

struct ProjClassPrior {
    double w = 0, l = 0, h = 0;  // metres: across the heading, along it, height
    double yaw = 0;              // ego yaw (rad) when yaw_prior = fixed
};

struct ProjPriorConfig {
    // Prompt classes, their groups and the group labels: Pro3DConfig's (docs/pro3d.md, Config keys).
    Pro3DConfig classes = Pro3DConfig::preset("pro3d_r101");
    // Per prompt class. Defaults: typical dimensions of the DAIR-V2X-I classes (a mid-size car,
    // a delivery van, a rigid truck, a city bus, an adult, a rider on a two/three-wheeler).
    std::map<std::string, ProjClassPrior> prior = {
        {"car", {1.9, 4.5, 1.6, 0}},          {"van", {2.0, 5.0, 2.0, 0}},
        {"truck", {2.6, 9.0, 3.2, 0}},        {"bus", {2.8, 11.0, 3.2, 0}},
        {"pedestrian", {0.6, 0.6, 1.7, 0}},   {"cyclist", {0.8, 1.8, 1.6, 0}},
        {"tricyclist", {0.8, 1.8, 1.6, 0}},   {"motorcyclist", {0.8, 1.8, 1.6, 0}},
        {"barrowlist", {0.8, 1.8, 1.6, 0}}};
    // fixed (default): a DAIR-V2X-I camera looks along the road, so traffic heads along the ego
    // x axis wherever it is in the image; facing_camera would turn an off-axis car by its
    // azimuth, which lanes do not do.
    YawPrior yaw_prior = YawPrior::fixed;
    double max_range = 250;           // metres (horizontal): farther ground points are unlifted
    float score_threshold = 0;        // export cut on the prompt's score (strict >)

    // Keys: "prior": {class: {"w", "l", "h", "yaw"}} (partial entries override the default
    // fields), "yaw_prior": "fixed" | "facing_camera", "max_range", "score_threshold". Unknown
    // keys, classes that are not prompt classes, non-positive sizes throw InputError naming `where`.
    static ProjPriorConfig from_json(const nlohmann::json& j, const std::string& where);
    static ProjPriorConfig from_file(const std::string& path);
    void validate(const std::string& where) const;
};

// Step 1-5 for one prompt; false (out untouched) when the ray misses the ground (step 2).
bool proj_prior_lift(const Prompt2D& p, const ProjPriorConfig& cfg, const CameraModel& cam, Box3D& out);

class ProjPriorDetector {
  public:
    explicit ProjPriorDetector(const ProjPriorConfig& cfg, CalibFormat fmt);
    const ProjPriorConfig& config() const { return cfg_; }
    const std::vector<std::string>& prompt_classes() const { return cfg_.classes.prompt_classes; }
    // prompts: original-image pixels of an img_w x img_h image (validated and clipped here).
    // out: boxes = every lifted prompt's box, exported / prompt_of / iou_2d / unsupported /
    // unlifted as Pro3DDetector's per-prompt mode; timing in ms_decode.
    void run(const CameraModel& cam, const std::vector<Prompt2D>& prompts, int img_w, int img_h,
             Pro3DFrameResult& out, const std::string& where);

  private:
    ProjPriorConfig cfg_;
    LabelExportConfig export_;
    std::vector<std::string> group_names_;  // head label -> group name (the export's class names)
    std::vector<int> glabel_;
    PromptLink link_;
};

}  // namespace p3d
