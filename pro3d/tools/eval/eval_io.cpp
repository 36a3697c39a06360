// pro3d eval plumbing: folders -> frames, text tables, JSON, PR plots (OpenCV drawing).
#include "pro3d/tools/eval/eval_io.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "engine/check.h"
#include "pro3d/models/data/camera.h"
#include "pro3d/models/bev/preprocess.h"

namespace p3d::eval {

namespace fs = std::filesystem;

namespace {

bool is_frame_file(const std::string& name) {
    if (name.size() != 10 || name.substr(6) != ".txt") return false;
    for (int i = 0; i < 6; ++i)
        if (!std::isdigit((unsigned char)name[i])) return false;
    return true;
}

std::string fmt(const char* f, double a, double b, double c) {
    char buf[160];
    std::snprintf(buf, sizeof buf, f, a, b, c);
    return buf;
}

}  // namespace

std::vector<EvalFrame> load_eval_frames(const std::string& gt_dir, const std::string& pred_dir,
                                        std::string* gt_kind) {
    std::error_code ec;
    if (!fs::is_directory(pred_dir, ec)) throw_input(pred_dir, ": prediction folder not found");
    if (!fs::is_directory(gt_dir, ec)) throw_input(gt_dir, ": ground-truth folder not found");
    std::vector<std::string> ids;
    for (const auto& e : fs::directory_iterator(pred_dir)) {
        std::string n = e.path().filename().string();
        if (e.is_regular_file() && is_frame_file(n)) ids.push_back(n.substr(0, 6));
    }
    std::sort(ids.begin(), ids.end());
    if (ids.empty()) throw_input(pred_dir, ": no prediction files named NNNNNN.txt");
    fs::path g(gt_dir);
    bool dair = fs::is_directory(g / "label" / "camera", ec);
    fs::path label_dir = g;
    if (!dair && fs::is_directory(g / "training" / "label_2", ec)) label_dir = g / "training" / "label_2";
    if (gt_kind) *gt_kind = dair ? "dair" : "kitti";
    std::vector<EvalFrame> frames;
    for (const std::string& id : ids) {
        EvalFrame f;
        f.id = id;
        f.dt = read_kitti_label((fs::path(pred_dir) / (id + ".txt")).string());
        if (dair) {
            fs::path lab = g / "label" / "camera" / (id + ".json");
            fs::path cal = g / "calib" / "virtuallidar_to_camera" / (id + ".json");
            fs::path intr = g / "calib" / "camera_intrinsic" / (id + ".json");
            if (!fs::exists(lab, ec)) throw_input(lab.string(), ": ground-truth label missing for prediction ", id);
            CameraModel cam = read_dair_camera(intr.string(), cal.string());
            f.gt = dair_to_kitti(read_dair_label(lab.string()), lidar2cam_from_mat4(cam.lidar2cam));
        } else {
            fs::path lab = label_dir / (id + ".txt");
            if (!fs::exists(lab, ec)) throw_input(lab.string(), ": ground-truth label missing for prediction ", id);
            f.gt = read_kitti_label(lab.string());
        }
        frames.push_back(std::move(f));
    }
    return frames;
}

std::string format_kitti_report(const KittiResult& r) {
    std::string out;
    for (size_t c = 0; c < r.classes.size(); ++c) {
        auto mo = min_overlaps(r.classes[c]);
        for (int s = 0; s < 2; ++s) {
            out += r.classes[c] + fmt(" AP@%.2f, %.2f, %.2f:", mo[s][0], mo[s][1], mo[s][2]) +
                   (s == 0 ? "  (strict)\n" : "  (loose)\n");
            const char* rows[3] = {"bbox AP:", "bev  AP:", "3d   AP:"};
            for (int m = 0; m < 3; ++m)
                out += rows[m] + fmt("%.4f, %.4f, %.4f\n", r.at(c, (Metric)m, (Set)s, 0).ap,
                                     r.at(c, (Metric)m, (Set)s, 1).ap, r.at(c, (Metric)m, (Set)s, 2).ap);
            if (r.compute_aos)
                out += "aos  AP:" + fmt("%.2f, %.2f, %.2f\n", r.at(c, kBbox, (Set)s, 0).aos_ap,
                                        r.at(c, kBbox, (Set)s, 1).aos_ap, r.at(c, kBbox, (Set)s, 2).aos_ap);
        }
    }
    if (r.classes.size() > 1) {
        out += "\nOverall AP@easy, moderate, hard:\n";
        const char* rows[3] = {"bbox AP:", "bev  AP:", "3d   AP:"};
        for (int m = 0; m < 3; ++m) {
            double v[3] = {0, 0, 0};
            for (int d = 0; d < 3; ++d) {
                for (size_t c = 0; c < r.classes.size(); ++c) v[d] += r.at(c, (Metric)m, kStrict, d).ap;
                v[d] /= (double)r.classes.size();
            }
            out += rows[m] + fmt("%.4f, %.4f, %.4f\n", v[0], v[1], v[2]);
        }
        if (r.compute_aos) {
            double v[3] = {0, 0, 0};
            for (int d = 0; d < 3; ++d) {
                for (size_t c = 0; c < r.classes.size(); ++c) v[d] += r.at(c, kBbox, kStrict, d).aos_ap;
                v[d] /= (double)r.classes.size();
            }
            out += "aos  AP:" + fmt("%.2f, %.2f, %.2f\n", v[0], v[1], v[2]);
        }
    }
    return out;
}

std::string format_summary(const KittiResult& r, Metric m, Set s) {
    std::string out = std::string(metric_name(m)) + " AP|R40, " + (s == kStrict ? "strict" : "loose") + " IoU:";
    for (size_t c = 0; c < r.classes.size(); ++c) {
        char b[64];
        std::snprintf(b, sizeof b, " %s %.2f", r.classes[c].c_str(), min_overlaps(r.classes[c])[s][m]);
        out += b;
    }
    out += "\n";
    char b[256];
    std::snprintf(b, sizeof b, "%-12s %8s %8s %8s   %s\n", "class", "Easy", "Moderate", "Hard", "valid GT (E/M/H)");
    out += b;
    for (size_t c = 0; c < r.classes.size(); ++c) {
        std::string name = r.classes[c] == "Car" ? "Vehicle" : r.classes[c];
        std::snprintf(b, sizeof b, "%-12s %8.2f %8.2f %8.2f   %d/%d/%d\n", name.c_str(), r.at(c, m, s, 0).ap,
                      r.at(c, m, s, 1).ap, r.at(c, m, s, 2).ap, r.at(c, m, s, 0).n_valid_gt,
                      r.at(c, m, s, 1).n_valid_gt, r.at(c, m, s, 2).n_valid_gt);
        out += b;
    }
    return out;
}

std::string format_coco(const CocoResult& c) {
    std::string out = "COCO 2D AP (IoU 0.50:0.95, all GT of the merged class)\n";
    char b[200];
    std::snprintf(b, sizeof b, "%-12s %8s %8s %8s %6s\n", "class", "mAP", "AP50", "AP75", "GT");
    out += b;
    for (const CocoClass& k : c.classes) {
        std::snprintf(b, sizeof b, "%-12s %8.2f %8.2f %8.2f %6d\n", k.cls.c_str(), k.map, k.ap50, k.ap75, k.n_gt);
        out += b;
    }
    std::snprintf(b, sizeof b, "%-12s %8.2f\n", "mean", c.map);
    out += b;
    return out;
}

nlohmann::json metrics_json(const KittiResult& r, const CocoResult& c) {
    nlohmann::json j = nlohmann::json::object();
    const char* sets[2] = {"strict", "loose"};
    for (size_t k = 0; k < r.classes.size(); ++k)
        for (int s = 0; s < 2; ++s)
            for (int d = 0; d < 3; ++d) {
                std::string post = std::string(difficulty_name(d)) + "_" + sets[s];
                std::string pre = "KITTI/" + r.classes[k];
                j[pre + "_3D_" + post] = r.at(k, k3d, (Set)s, d).ap;
                j[pre + "_BEV_" + post] = r.at(k, kBev, (Set)s, d).ap;
                j[pre + "_2D_" + post] = r.at(k, kBbox, (Set)s, d).ap;
                if (r.compute_aos) j[pre + "_AOS_" + post] = r.at(k, kBbox, (Set)s, d).aos_ap;
            }
    if (r.classes.size() > 1)
        for (int d = 0; d < 3; ++d)
            for (int m = 0; m < 3; ++m) {
                double v = 0;
                for (size_t k = 0; k < r.classes.size(); ++k) v += r.at(k, (Metric)m, kStrict, d).ap;
                j[std::string("KITTI/Overall_") + metric_name((Metric)m) + "_" + difficulty_name(d)] =
                    v / (double)r.classes.size();
            }
    for (const CocoClass& k : c.classes) {
        j["COCO/" + k.cls + "_2D_mAP"] = k.map;
        j["COCO/" + k.cls + "_2D_AP50"] = k.ap50;
        j["COCO/" + k.cls + "_2D_AP75"] = k.ap75;
    }
    j["COCO/mAP"] = c.map;
    return j;
}

std::vector<std::string> plot_pr_curves(const KittiResult& r, Metric m, Set s, const std::string& dir) {
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (!fs::is_directory(dir, ec)) throw_input(dir, ": cannot create plot folder");
    std::vector<std::string> written;
    const int W = 640, H = 480, x0 = 60, y0 = 40, x1 = W - 20, y1 = H - 50;
    const cv::Scalar colors[3] = {{60, 160, 60}, {200, 120, 30}, {40, 40, 210}};
    for (size_t c = 0; c < r.classes.size(); ++c) {
        cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
        auto px = [&](double rec, double pre) {
            return cv::Point((int)std::lround(x0 + rec * (x1 - x0)), (int)std::lround(y1 - pre * (y1 - y0)));
        };
        for (int g = 0; g <= 10; ++g) {
            double v = g / 10.0;
            cv::line(img, px(v, 0), px(v, 1), cv::Scalar(225, 225, 225), 1);
            cv::line(img, px(0, v), px(1, v), cv::Scalar(225, 225, 225), 1);
            char b[16];
            std::snprintf(b, sizeof b, "%.1f", v);
            cv::putText(img, b, px(v, 0) + cv::Point(-10, 18), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
            cv::putText(img, b, px(0, v) + cv::Point(-35, 4), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
        }
        cv::rectangle(img, px(0, 1), px(1, 0), cv::Scalar(0, 0, 0), 1);
        char title[200];
        std::snprintf(title, sizeof title, "%s  %s  %s IoU %.2f  (R40)", r.classes[c].c_str(), metric_name(m),
                      s == kStrict ? "strict" : "loose", min_overlaps(r.classes[c])[s][m]);
        cv::putText(img, title, cv::Point(x0, 25), cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0, 0, 0), 1,
                    cv::LINE_AA);
        cv::putText(img, "recall", cv::Point((x0 + x1) / 2 - 20, H - 12), cv::FONT_HERSHEY_SIMPLEX, 0.5,
                    cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
        cv::putText(img, "precision", cv::Point(2, y0 - 8), cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1,
                    cv::LINE_AA);
        for (int d = 0; d < 3; ++d) {
            const Curve& cv_ = r.at(c, m, s, d);
            size_t n = std::min<size_t>(cv_.thresholds.size(), kSamplePts);
            // Interpolated precision (the curve AP_R40 sums) against the recall reached at each
            // score threshold, as a step curve.
            for (size_t k = 0; k < n; ++k) {
                double rec0 = k == 0 ? 0.0 : cv_.raw_recall[k - 1];
                cv::line(img, px(rec0, cv_.precision[k]), px(cv_.raw_recall[k], cv_.precision[k]), colors[d], 2,
                         cv::LINE_AA);
                if (k + 1 < n)
                    cv::line(img, px(cv_.raw_recall[k], cv_.precision[k]),
                             px(cv_.raw_recall[k], cv_.precision[k + 1]), colors[d], 2, cv::LINE_AA);
            }
            char lab[96];
            std::snprintf(lab, sizeof lab, "%s  AP %.2f  (%d GT)", difficulty_name(d), cv_.ap, cv_.n_valid_gt);
            cv::Point lp = px(0.03, 0.22 - 0.07 * d);
            cv::line(img, lp, lp + cv::Point(25, 0), colors[d], 2);
            cv::putText(img, lab, lp + cv::Point(32, 5), cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1,
                        cv::LINE_AA);
        }
        std::string path = (fs::path(dir) / ("pr_" + r.classes[c] + "_" + metric_name(m) + "_" +
                                            (s == kStrict ? "strict" : "loose") + ".png"))
                               .string();
        write_image_file(path, img);
        written.push_back(path);
    }
    return written;
}

}  // namespace p3d::eval
