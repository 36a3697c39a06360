// KITTI R40 evaluation: a line-by-line port of the traveller59 / BEVHeight eval.py logic
// (clean_data, compute_statistics_jit, get_thresholds, eval_class, get_mAP_R40) with exact IoU.
#include "pro3d/tools/eval/kitti_eval.h"

#include <algorithm>
#include <cctype>
#include <cmath>

#include "pro3d/tools/eval/iou.h"

namespace p3d::eval {

namespace {

std::string lower(std::string s) {
    for (char& c : s) c = (char)std::tolower((unsigned char)c);
    return s;
}

Box3D to_box3d(const KittiObject& o) { return {o.x, o.y, o.z, o.l, o.h, o.w, o.ry}; }

}  // namespace

std::array<std::array<double, 3>, 2> min_overlaps(const std::string& cls) {
    // Rows of kitti_eval's overlap_0_7 (strict) and overlap_0_5 (loose); columns bbox, bev, 3d.
    if (cls == "Car" || cls == "Bus") return {{{0.7, 0.7, 0.7}, {0.7, 0.5, 0.5}}};
    return {{{0.5, 0.5, 0.5}, {0.5, 0.25, 0.25}}};  // Pedestrian, Cyclist, Person_sitting
}

const char* metric_name(Metric m) { return m == kBbox ? "2D" : m == kBev ? "BEV" : "3D"; }
const char* difficulty_name(int d) { return d == 0 ? "easy" : d == 1 ? "moderate" : "hard"; }

CleanData clean_data(const EvalFrame& f, const std::string& cls, int difficulty) {
    static const double kMinHeight[3] = {40, 25, 25};
    static const double kMaxOcc[3] = {0, 1, 2};
    static const double kMaxTrunc[3] = {0.15, 0.3, 0.5};
    CleanData cd;
    for (const KittiObject& g : f.gt) {
        std::string name = merged_class(g.type);
        std::string raw = lower(g.type);
        double height = g.box2d[3] - g.box2d[1];
        int valid_class = -1;
        if (name == cls)
            valid_class = 1;
        else if (cls == "Pedestrian" && raw == "person_sitting")
            valid_class = 0;
        bool ignore = g.occluded > kMaxOcc[difficulty] || g.truncated > kMaxTrunc[difficulty] ||
                      height <= kMinHeight[difficulty];
        if (valid_class == 1 && !ignore) {
            cd.ignored_gt.push_back(0);
            cd.n_valid_gt++;
        } else if (valid_class == 0 || (ignore && valid_class == 1)) {
            cd.ignored_gt.push_back(1);
        } else {
            cd.ignored_gt.push_back(-1);
        }
        if (name == "DontCare") cd.dontcare.push_back(g.box2d);
    }
    for (const KittiObject& d : f.dt) {
        int valid_class = merged_class(d.type) == cls ? 1 : -1;
        double height = std::fabs(d.box2d[3] - d.box2d[1]);
        // The height test comes first: a small detection of ANY class is "ignored" (1).
        if (height < kMinHeight[difficulty])
            cd.ignored_dt.push_back(1);
        else if (valid_class == 1)
            cd.ignored_dt.push_back(0);
        else
            cd.ignored_dt.push_back(-1);
    }
    return cd;
}

std::vector<double> frame_overlaps(const EvalFrame& f, Metric m) {
    size_t nd = f.dt.size(), ng = f.gt.size();
    std::vector<double> ov(nd * ng, 0.0);
    for (size_t j = 0; j < nd; ++j)
        for (size_t i = 0; i < ng; ++i) {
            const KittiObject& d = f.dt[j];
            const KittiObject& g = f.gt[i];
            double v = 0;
            if (m == kBbox)
                v = iou_2d(d.box2d, g.box2d);
            else if (m == kBev)
                v = iou_bev(to_box3d(d).bev(), to_box3d(g).bev());
            else
                v = iou_3d(to_box3d(d), to_box3d(g));
            ov[j * ng + i] = v;
        }
    return ov;
}

Stats compute_statistics(const EvalFrame& f, const std::vector<double>& overlaps, const CleanData& cd, Metric m,
                         double min_overlap, double thresh, bool compute_fp, bool compute_aos,
                         std::vector<double>* tp_scores) {
    const size_t nd = f.dt.size(), ng = f.gt.size();
    std::vector<char> assigned(nd, 0), below(nd, 0);
    if (compute_fp)
        for (size_t j = 0; j < nd; ++j) below[j] = f.dt[j].score < thresh;
    const double kNoDetection = -10000000.0;
    Stats st;
    std::vector<double> delta;
    for (size_t i = 0; i < ng; ++i) {
        if (cd.ignored_gt[i] == -1) continue;
        long det_idx = -1;
        double valid_detection = kNoDetection;
        double max_overlap = 0;
        bool assigned_ignored_det = false;
        for (size_t j = 0; j < nd; ++j) {
            if (cd.ignored_dt[j] == -1 || assigned[j] || below[j]) continue;
            double overlap = overlaps[j * ng + i];
            double score = f.dt[j].score;
            if (!compute_fp && overlap > min_overlap && score > valid_detection) {
                det_idx = (long)j;
                valid_detection = score;
            } else if (compute_fp && overlap > min_overlap && (overlap > max_overlap || assigned_ignored_det) &&
                       cd.ignored_dt[j] == 0) {
                max_overlap = overlap;
                det_idx = (long)j;
                valid_detection = 1;
                assigned_ignored_det = false;
            } else if (compute_fp && overlap > min_overlap && valid_detection == kNoDetection &&
                       cd.ignored_dt[j] == 1) {
                det_idx = (long)j;
                valid_detection = 1;
                assigned_ignored_det = true;
            }
        }
        if (valid_detection == kNoDetection && cd.ignored_gt[i] == 0) {
            st.fn++;
        } else if (valid_detection != kNoDetection && (cd.ignored_gt[i] == 1 || cd.ignored_dt[det_idx] == 1)) {
            assigned[det_idx] = 1;
        } else if (valid_detection != kNoDetection) {
            st.tp++;
            if (tp_scores) tp_scores->push_back(f.dt[det_idx].score);
            if (compute_aos) delta.push_back(f.gt[i].alpha - f.dt[det_idx].alpha);
            assigned[det_idx] = 1;
        }
    }
    if (compute_fp) {
        for (size_t j = 0; j < nd; ++j)
            if (!(assigned[j] || cd.ignored_dt[j] == -1 || cd.ignored_dt[j] == 1 || below[j])) st.fp++;
        int nstuff = 0;
        if (m == kBbox) {
            for (const Box2D& dc : cd.dontcare)
                for (size_t j = 0; j < nd; ++j) {
                    if (assigned[j] || cd.ignored_dt[j] == -1 || cd.ignored_dt[j] == 1 || below[j]) continue;
                    if (overlap_over_first(f.dt[j].box2d, dc) > min_overlap) {
                        assigned[j] = 1;
                        nstuff++;
                    }
                }
        }
        st.fp -= nstuff;
        if (compute_aos) {
            double s = 0;
            for (double d : delta) s += (1.0 + std::cos(d)) / 2.0;
            st.similarity = (st.tp > 0 || st.fp > 0) ? s : -1;
        }
    }
    return st;
}

std::vector<double> r40_thresholds(std::vector<double> scores, int num_gt) {
    std::sort(scores.begin(), scores.end(), [](double a, double b) { return a > b; });
    std::vector<double> out;
    double current_recall = 0;
    const size_t n = scores.size();
    for (size_t i = 0; i < n; ++i) {
        double l_recall = (double)(i + 1) / num_gt;
        double r_recall = i + 1 < n ? (double)(i + 2) / num_gt : l_recall;
        if ((r_recall - current_recall) < (current_recall - l_recall) && i + 1 < n) continue;
        out.push_back(scores[i]);
        current_recall += 1.0 / (kSamplePts - 1.0);
    }
    return out;
}

double ap_r40(const std::array<double, kSamplePts>& p) {
    double s = 0;
    for (int i = 1; i < kSamplePts; ++i) s += p[i];
    return s / 40 * 100;
}

KittiResult kitti_eval(const std::vector<EvalFrame>& frames, const std::vector<std::string>& classes) {
    KittiResult res;
    res.classes = classes;
    res.curves.resize(classes.size());
    // AOS as BEVHeight's kitti_eval decides it: some frame has a detection (its alpha is not
    // looked at) and the first GT alpha is not -10. The original reads the first line of the first
    // frame (and crashes when that frame has no GT); we take the first GT line in frame order.
    bool pred_alpha = false, gt_alpha = false, seen_gt = false;
    for (const EvalFrame& f : frames) {
        if (!f.dt.empty()) pred_alpha = true;
        if (!seen_gt && !f.gt.empty()) {
            seen_gt = true;
            gt_alpha = f.gt[0].alpha != -10;
        }
    }
    res.compute_aos = pred_alpha && gt_alpha;
    for (int mi = 0; mi < 3; ++mi) {
        Metric m = (Metric)mi;
        std::vector<std::vector<double>> ovs;
        ovs.reserve(frames.size());
        for (const EvalFrame& f : frames) ovs.push_back(frame_overlaps(f, m));
        bool aos = res.compute_aos && m == kBbox;
        for (size_t c = 0; c < classes.size(); ++c) {
            auto mo = min_overlaps(classes[c]);
            for (int diff = 0; diff < 3; ++diff) {
                std::vector<CleanData> cds;
                int n_valid = 0;
                for (const EvalFrame& f : frames) {
                    cds.push_back(clean_data(f, classes[c], diff));
                    n_valid += cds.back().n_valid_gt;
                }
                for (int s = 0; s < 2; ++s) {
                    double thr = mo[s][mi];
                    Curve& cv = res.curves[c][mi][s][diff];
                    cv.n_valid_gt = n_valid;
                    std::vector<double> scores;
                    for (size_t k = 0; k < frames.size(); ++k)
                        compute_statistics(frames[k], ovs[k], cds[k], m, thr, 0.0, false, false, &scores);
                    if (n_valid > 0) cv.thresholds = r40_thresholds(scores, n_valid);
                    size_t nt = std::min<size_t>(cv.thresholds.size(), kSamplePts);
                    for (size_t t = 0; t < nt; ++t) {
                        double tp = 0, fp = 0, fn = 0, sim = 0;
                        for (size_t k = 0; k < frames.size(); ++k) {
                            Stats st = compute_statistics(frames[k], ovs[k], cds[k], m, thr, cv.thresholds[t], true,
                                                          aos, nullptr);
                            tp += st.tp;
                            fp += st.fp;
                            fn += st.fn;
                            if (st.similarity != -1) sim += st.similarity;
                        }
                        cv.recall[t] = tp + fn > 0 ? tp / (tp + fn) : 0;
                        cv.raw_recall[t] = cv.recall[t];
                        cv.precision[t] = tp + fp > 0 ? tp / (tp + fp) : 0;
                        if (aos) cv.aos[t] = tp + fp > 0 ? sim / (tp + fp) : 0;
                    }
                    for (size_t t = 0; t < nt; ++t) {
                        for (size_t u = t + 1; u < nt; ++u) {
                            cv.precision[t] = std::max(cv.precision[t], cv.precision[u]);
                            cv.recall[t] = std::max(cv.recall[t], cv.recall[u]);
                            if (aos) cv.aos[t] = std::max(cv.aos[t], cv.aos[u]);
                        }
                    }
                    cv.ap = ap_r40(cv.precision);
                    cv.aos_ap = aos ? ap_r40(cv.aos) : 0;
                }
            }
        }
    }
    return res;
}

}  // namespace p3d::eval
