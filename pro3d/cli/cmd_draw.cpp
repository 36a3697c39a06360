// pro3d draw: 3D boxes (ground truth green, predictions red) drawn on the image, with a BEV plot
// (ego x up, ego y to the left, 10 m grid) beside it. Labels: KITTI .txt (camera frame, bottom
// centre; GT from dair2kitti or predictions from pro3d detect) or DAIR label/camera .json (ego).
// Boxes are drawn ground-aligned in the ego frame: KITTI ry is turned back into the ego yaw with
// BEVHeight's rule yaw = pi/2 - ry (the GT convention differs by pi, which draws the same box).
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "engine/check.h"
#include "pro3d/models/bev/export_labels.h"
#include "pro3d/models/bev/preprocess.h"
#include "pro3d/cli/cli.h"
#include "pro3d/models/data/camera.h"
#include "pro3d/models/data/labels.h"
#include "weights_io/json_depth.h"

namespace p3d::cli {

namespace {

struct DrawBox {
    Box3D b;  // ego frame, bottom centre; dx = width, dy = length (along yaw)
    std::string label;
};

bool ends_with(const std::string& s, const std::string& e) {
    return s.size() >= e.size() && s.compare(s.size() - e.size(), e.size(), e) == 0;
}

std::vector<DrawBox> read_boxes(const std::string& path, const CameraModel& cam) {
    std::vector<DrawBox> out;
    if (ends_with(path, ".json")) {
        // DAIR label/camera JSON, or pro3d detect's JSON ({"objects": [...]})
        std::string text = read_text_file(path);
        nlohmann::json j;
        try {
            check_json_depth(text, path);
            j = nlohmann::json::parse(text);
        } catch (const nlohmann::json::exception& e) {
            throw_input(path, ": invalid JSON (", e.what(), ")");
        }
        if (j.is_object() && j.contains("objects")) {
            try {
                for (const auto& o : j["objects"]) {
                    const auto& e = o.at("ego");
                    DrawBox d;
                    d.b.x = e.at("x").get<float>(), d.b.y = e.at("y").get<float>(), d.b.z = e.at("z").get<float>();
                    d.b.dx = e.at("w").get<float>(), d.b.dy = e.at("l").get<float>(), d.b.dz = e.at("h").get<float>();
                    d.b.yaw = e.at("yaw").get<float>();
                    d.label = o.at("class").get<std::string>();
                    out.push_back(d);
                }
            } catch (const nlohmann::json::exception& e) {
                throw_input(path, ": detections JSON: ", e.what());
            }
            return out;
        }
        for (const DairObject& o : read_dair_label(path)) {
            DrawBox d;
            d.b.x = (float)o.x, d.b.y = (float)o.y, d.b.z = (float)(o.z - o.h / 2);
            d.b.dx = (float)o.w, d.b.dy = (float)o.l, d.b.dz = (float)o.h, d.b.yaw = (float)o.rotation;
            d.label = o.type;
            out.push_back(d);
        }
        return out;
    }
    for (const KittiObject& o : read_kitti_label(path)) {
        Vec3 p = mat4_apply_point(cam.cam2lidar, {o.x, o.y, o.z});
        DrawBox d;
        d.b.x = (float)p[0], d.b.y = (float)p[1], d.b.z = (float)p[2];
        d.b.dx = (float)o.w, d.b.dy = (float)o.l, d.b.dz = (float)o.h;
        d.b.yaw = (float)(M_PI / 2 - o.ry);
        d.b.score = (float)o.score;
        d.label = o.type + (o.has_score ? " " + py_round4(o.score).substr(0, 4) : "");
        out.push_back(d);
    }
    return out;
}

// Draws the 12 edges of the box; edges with an end behind the camera are skipped.
void draw_box_image(cv::Mat& img, const CameraModel& cam, const DrawBox& d, const cv::Scalar& col) {
    double c[8][3];
    box_corners_ego(d.b, c);
    cv::Point2d px[8];
    bool ok[8];
    for (int i = 0; i < 8; ++i) {
        double u = 0, v = 0;
        ok[i] = cam.project(mat4_apply_point(cam.lidar2cam, {c[i][0], c[i][1], c[i][2]}), u, v) &&
                std::fabs(u) < 1e5 && std::fabs(v) < 1e5;
        px[i] = {u, v};
    }
    static const int edges[12][2] = {{0, 1}, {1, 2}, {2, 3}, {3, 0}, {4, 5}, {5, 6},
                                     {6, 7}, {7, 4}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};
    const int th = std::max(1, img.cols / 640);
    for (const auto& e : edges)
        if (ok[e[0]] && ok[e[1]]) cv::line(img, px[e[0]], px[e[1]], col, th, cv::LINE_AA);
    // front face marker: the heading edge (corners 0-1 are at +length/2)
    if (ok[0] && ok[5]) cv::line(img, px[0], px[5], col, th, cv::LINE_AA);
    if (ok[1] && ok[4]) cv::line(img, px[1], px[4], col, th, cv::LINE_AA);
    if (ok[4] && !d.label.empty())
        cv::putText(img, d.label, px[4] + cv::Point2d(2, -4), cv::FONT_HERSHEY_SIMPLEX, 0.4 * th, col, th);
}

struct BevView {
    double x0, x1, y0, y1;  // ego range shown
    int w, h;
    cv::Point2d at(double x, double y) const {  // ego x -> up, ego y -> left
        return {(y1 - y) / (y1 - y0) * w, (x1 - x) / (x1 - x0) * h};
    }
};

void draw_box_bev(cv::Mat& bev, const BevView& v, const DrawBox& d, const cv::Scalar& col) {
    double c[8][3];
    box_corners_ego(d.b, c);
    std::vector<cv::Point> pts;
    for (int i = 0; i < 4; ++i) pts.push_back(v.at(c[i][0], c[i][1]));
    cv::polylines(bev, pts, true, col, 1, cv::LINE_AA);
    cv::line(bev, v.at((c[0][0] + c[1][0]) / 2, (c[0][1] + c[1][1]) / 2), v.at(d.b.x, d.b.y), col, 1, cv::LINE_AA);
}

}  // namespace

void add_draw_cmd(CLI::App& app) {
    auto* sub = app.add_subcommand("draw", "draw 3D boxes on the image and a BEV plot beside it");
    static std::string image, calib, format = "dair", labels, pred, out;
    static std::vector<double> range{0.0, 102.4, -51.2, 51.2};
    sub->add_option("--image", image, "image file")->required();
    sub->add_option("--calib", calib, "calibration (as for pro3d detect)")->required();
    sub->add_option("--format", format, "calibration format: dair | kitti | rope3d");
    sub->add_option("--labels", labels, "ground truth: KITTI .txt or DAIR label/camera .json")->required();
    sub->add_option("--pred", pred, "predictions: KITTI .txt or pro3d detect .json");
    sub->add_option("--bev-range", range, "BEV plot range: XMIN XMAX YMIN YMAX (ego metres)")->expected(4);
    sub->add_option("--out", out, "output image (.png / .jpg)")->required();
    static bool exif_rotate = false;
    sub->add_flag("--exif-rotate", exif_rotate, "apply a JPEG's EXIF Orientation tag (default: pixels as stored, as PIL's Image.open)");
    sub->callback([] {
        const CalibFormat fmt = parse_calib_format(format);
        if (!(range[1] > range[0]) || !(range[3] > range[2]))
            throw_input("--bev-range: need XMIN < XMAX and YMIN < YMAX");
        cv::Mat img = read_image_bgr(image, exif_rotate);
        CameraModel cam = load_camera(calib, fmt);
        cam.img_w = img.cols;
        cam.img_h = img.rows;
        std::vector<DrawBox> gt = read_boxes(labels, cam), pr;
        if (!pred.empty()) pr = read_boxes(pred, cam);
        const cv::Scalar green(60, 200, 60), red(40, 40, 235);
        for (const DrawBox& d : gt) draw_box_image(img, cam, d, green);
        for (const DrawBox& d : pr) draw_box_image(img, cam, d, red);
        BevView v{range[0], range[1], range[2], range[3], 0, img.rows};
        v.w = std::max(1, (int)std::lround(img.rows * (range[3] - range[2]) / (range[1] - range[0])));
        cv::Mat bev(img.rows, v.w, CV_8UC3, cv::Scalar(30, 30, 30));
        for (double x = std::ceil(range[0] / 10) * 10; x <= range[1]; x += 10)
            cv::line(bev, v.at(x, range[2]), v.at(x, range[3]), cv::Scalar(70, 70, 70), 1);
        for (double y = std::ceil(range[2] / 10) * 10; y <= range[3]; y += 10)
            cv::line(bev, v.at(range[0], y), v.at(range[1], y), cv::Scalar(70, 70, 70), 1);
        // camera position and the image's left/right rays on the ground
        Vec3 o = mat4_apply_point(cam.cam2lidar, {0, 0, 0});
        const Mat3 Ki = mat3_inverse(cam.K);
        for (double u : {0.0, (double)img.cols}) {
            Vec3 r = mat3_apply(Ki, {u, (double)img.rows, 1.0});
            Vec3 far = mat4_apply_point(cam.cam2lidar, {r[0] * 200, r[1] * 200, r[2] * 200});
            cv::line(bev, v.at(o[0], o[1]), v.at(far[0], far[1]), cv::Scalar(120, 120, 0), 1, cv::LINE_AA);
        }
        cv::circle(bev, v.at(o[0], o[1]), 4, cv::Scalar(255, 255, 0), cv::FILLED);
        for (const DrawBox& d : gt) draw_box_bev(bev, v, d, green);
        for (const DrawBox& d : pr) draw_box_bev(bev, v, d, red);
        cv::putText(bev, "GT " + std::to_string(gt.size()) + "  pred " + std::to_string(pr.size()), {8, 20},
                    cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(230, 230, 230), 1);
        cv::Mat canvas;
        cv::hconcat(img, bev, canvas);
        write_image_file(out, canvas);
        std::printf("%s: %zu ground-truth and %zu predicted boxes\n", out.c_str(), gt.size(), pr.size());
        exit_code = 0;
    });
}

}  // namespace p3d::cli
