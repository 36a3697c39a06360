#pragma once
// Folder loading, printed tables, JSON metrics and PR plots for `pro3d eval`.
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "pro3d/tools/eval/coco_eval.h"
#include "pro3d/tools/eval/kitti_eval.h"

namespace p3d::eval {

// Frames to evaluate = the prediction files named NNNNNN.txt (6 digits), sorted; the GT of each
// id comes from `gt_dir`, which is either a KITTI label folder, a KITTI root with
// training/label_2, or a DAIR-V2X-I folder (label/camera + calib/virtuallidar_to_camera, converted
// with dair2kitti). `gt_kind` receives "kitti" or "dair".
std::vector<EvalFrame> load_eval_frames(const std::string& gt_dir, const std::string& pred_dir,
                                        std::string* gt_kind = nullptr);

// The blocks the original prints ("Car AP@0.70, 0.70, 0.70:" / bbox / bev / 3d / aos, both sets,
// then "Overall" over the strict set).
std::string format_kitti_report(const KittiResult& r);
// One paper-style table of a metric and set: classes x Easy/Moderate/Hard.
std::string format_summary(const KittiResult& r, Metric m, Set s);
std::string format_coco(const CocoResult& c);

// Keys as BEVHeight's evaluator names them: KITTI/<Cls>_{3D,BEV,2D}_<diff>_{strict,loose},
// KITTI/Overall_{3D,BEV,2D}_<diff> (strict mean), plus KITTI/<Cls>_AOS_<diff>_<set> and
// COCO/<Cls>_2D_{mAP,AP50,AP75}, COCO/mAP.
nlohmann::json metrics_json(const KittiResult& r, const CocoResult& c);

// One PNG per class: precision-recall curves of the three difficulties for a metric and set.
// Returns the paths written.
std::vector<std::string> plot_pr_curves(const KittiResult& r, Metric m, Set s, const std::string& dir);

}  // namespace p3d::eval
