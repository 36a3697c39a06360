#pragma once
// The KITTI R40 protocol as BEVHeight runs it on DAIR-V2X-I (docs/eval.md):
// per class, difficulty (Easy/Moderate/Hard), metric (2D bbox / BEV / 3D) and threshold set
// (strict / loose): clean_data ignore rules, two-pass greedy matching, the 41-threshold selection
// (every TP is a threshold when n_valid_gt <= 41), monotone precision, AP_R40 over slots 1..40,
// and AOS on the 2D metric.
#include <array>
#include <string>
#include <vector>

#include "pro3d/models/data/labels.h"
#include "pro3d/tools/eval/iou.h"

namespace p3d::eval {

// Ground truth and detections of one frame (KITTI labels; detections carry scores).
struct EvalFrame {
    std::string id;
    std::vector<KittiObject> gt, dt;
};

enum Metric { kBbox = 0, kBev = 1, k3d = 2 };
enum Set { kStrict = 0, kLoose = 1 };
constexpr int kSamplePts = 41;

// IoU thresholds min_overlap[set][metric] of an evaluation class (Car, Pedestrian, Cyclist, Bus).
std::array<std::array<double, 3>, 2> min_overlaps(const std::string& cls);
const char* metric_name(Metric m);    // "2D", "BEV", "3D" (key spelling)
const char* difficulty_name(int d);  // "easy", "moderate", "hard"

// One precision/recall curve: slot k belongs to thresholds[k] (unused slots 0).
struct Curve {
    int n_valid_gt = 0;
    std::vector<double> thresholds;
    std::array<double, kSamplePts> precision{}, recall{}, aos{};  // made monotone as the original
    std::array<double, kSamplePts> raw_recall{};                     // recall at each threshold (plots)
    double ap = 0, aos_ap = 0;  // R40, in percent
};

struct KittiResult {
    std::vector<std::string> classes;
    bool compute_aos = false;
    // curves[class][metric][set][difficulty]
    std::vector<std::array<std::array<std::array<Curve, 3>, 2>, 3>> curves;
    const Curve& at(size_t cls, Metric m, Set s, int diff) const { return curves[cls][m][s][diff]; }
};

// Evaluates `classes` (default Car, Pedestrian, Cyclist = BEVHeight's DAIR list) over the frames.
// Object types are compared after merged_class() (Van/Truck/Bus -> Car, ...).
KittiResult kitti_eval(const std::vector<EvalFrame>& frames,
                       const std::vector<std::string>& classes = {"Car", "Pedestrian", "Cyclist"});

// AP_R40 of a precision array: 100 * sum(precision[1..40]) / 40.
double ap_r40(const std::array<double, kSamplePts>& precision);
// get_thresholds of the original: score thresholds from the TP scores (sorted descending here).
std::vector<double> r40_thresholds(std::vector<double> tp_scores, int n_valid_gt);

// Per-frame ignore flags of one class and difficulty (clean_data): gt 0 valid, 1 ignored,
// -1 other class; dt 0 valid, 1 ignored (too small, any class), -1 other class.
struct CleanData {
    int n_valid_gt = 0;
    std::vector<int> ignored_gt, ignored_dt;
    std::vector<Box2D> dontcare;
};
CleanData clean_data(const EvalFrame& f, const std::string& cls, int difficulty);

// Overlap matrix [dt][gt] of one frame for a metric.
std::vector<double> frame_overlaps(const EvalFrame& f, Metric m);

// compute_statistics of the original for one frame. Pass 1: compute_fp = false (collects the TP
// scores in `tp_scores`); pass 2: compute_fp = true with a score threshold.
struct Stats {
    int tp = 0, fp = 0, fn = 0;
    double similarity = -1;
};
Stats compute_statistics(const EvalFrame& f, const std::vector<double>& overlaps, const CleanData& cd, Metric m,
                         double min_overlap, double thresh, bool compute_fp, bool compute_aos,
                         std::vector<double>* tp_scores);

}  // namespace p3d::eval
