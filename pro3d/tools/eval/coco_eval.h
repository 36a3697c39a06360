#pragma once
// COCO-style 2D box mAP (IoU 0.50:0.05:0.95, 101 recall points, up to 100 detections per
// frame, greedy matching by score with IoU >= t), per merged class (docs/eval.md).
#include <array>
#include <string>
#include <vector>

#include "pro3d/tools/eval/kitti_eval.h"

namespace p3d::eval {

struct CocoClass {
    std::string cls;
    int n_gt = 0;
    std::array<double, 10> ap{};  // per IoU threshold 0.50 .. 0.95, percent; -1 when n_gt == 0
    double map = -1, ap50 = -1, ap75 = -1;
};

struct CocoResult {
    std::vector<CocoClass> classes;
    double map = -1;  // mean over classes with GT
};

CocoResult coco_eval(const std::vector<EvalFrame>& frames,
                     const std::vector<std::string>& classes = {"Car", "Pedestrian", "Cyclist"});

// AP of one pooled list (scores, tp flags) with n_gt positives: 101-point interpolated precision.
double coco_ap(const std::vector<double>& scores, const std::vector<char>& tp, int n_gt);

}  // namespace p3d::eval
