// Frame pixels in, result structs and their text forms out.
#include <cmath>

#include <opencv2/imgproc.hpp>

#include <nlohmann/json.hpp>

#include "pro3d/api/api_impl.h"

namespace pro3d {

cv::Mat as_bgr(const Image& im, cv::Mat& scratch, const std::string& where) {
    if (!im.data) p3d::throw_input(where, ": image has no pixel data");
    if (im.width < 1 || im.height < 1 || im.width > 1 << 15 || im.height > 1 << 15)
        p3d::throw_input(where, ": image size ", im.width, "x", im.height, " out of range (1..32768)");
    if (im.stride < (size_t)im.width * 3) p3d::throw_input(where, ": row stride ", im.stride, " < 3 * width");
    cv::Mat view(im.height, im.width, CV_8UC3, const_cast<std::uint8_t*>(im.data), im.stride);
    if (im.format == PixelFormat::bgr) return view;
    cv::cvtColor(view, scratch, cv::COLOR_RGB2BGR);
    return scratch;
}

Box3D to_api(const p3d::ExportedBox& e) {
    Box3D b;
    to_api(e, b);
    return b;
}

void to_api(const p3d::ExportedBox& e, Box3D& b) {
    b.x = e.ego.x;
    b.y = e.ego.y;
    b.z = e.ego.z;
    b.w = e.ego.dx;
    b.l = e.ego.dy;
    b.h = e.ego.dz;
    b.yaw = e.ego.yaw;
    b.class_index = e.ego.label;
    b.label.assign(e.type);
    b.score = e.score;
    b.camera = {e.cam_x, e.cam_y, e.cam_z, e.h, e.w, e.l, e.ry, e.alpha, {e.x1, e.y1, e.x2, e.y2}};
    b.prompt = -1;
    b.iou_2d = 0;
    b.unsupported = false;
}

p3d::ExportedBox to_engine(const Box3D& b) {
    p3d::ExportedBox e;
    e.type = b.label;
    e.score = b.score;
    e.ego.x = b.x;
    e.ego.y = b.y;
    e.ego.z = b.z;
    e.ego.dx = b.w;
    e.ego.dy = b.l;
    e.ego.dz = b.h;
    e.ego.yaw = b.yaw;
    e.ego.score = b.score;
    e.ego.label = b.class_index;
    e.alpha = b.camera.alpha;
    e.ry = b.camera.ry;
    e.cam_x = b.camera.x;
    e.cam_y = b.camera.y;
    e.cam_z = b.camera.z;
    e.h = b.camera.h;
    e.w = b.camera.w;
    e.l = b.camera.l;
    e.x1 = b.camera.box2d[0];
    e.y1 = b.camera.box2d[1];
    e.x2 = b.camera.box2d[2];
    e.y2 = b.camera.box2d[3];
    return e;
}

namespace {
std::vector<p3d::ExportedBox> engine_boxes(const std::vector<Box3D>& boxes) {
    std::vector<p3d::ExportedBox> v;
    v.reserve(boxes.size());
    for (const Box3D& b : boxes) v.push_back(to_engine(b));
    return v;
}
}  // namespace

std::string Result::kitti_labels() const { return p3d::kitti_label_text(engine_boxes(boxes)); }

std::string Result::json(const std::vector<std::pair<std::string, std::string>>& extra) const {
    nlohmann::json j = p3d::detections_json(engine_boxes(boxes));
    if (prompted) {  // the 2D <-> 3D link (docs/pro3d.md)
        nlohmann::json& objs = j["objects"];
        for (size_t i = 0; i < boxes.size(); ++i) {
            const Box3D& b = boxes[i];
            objs[i]["prompt"] = b.prompt;
            objs[i]["iou_2d"] = b.iou_2d;
            objs[i]["unsupported"] = b.unsupported;
        }
        j["unlifted"] = unlifted;
    }
    if (drift_px >= 0)  // a model with a scene prior; +inf (alignment failed) is written as null
        j["drift"] = {{"score_px", std::isfinite(drift_px) ? nlohmann::json(drift_px) : nlohmann::json()},
                      {"warning", drift_warning}};
    for (const auto& [k, v] : extra) j[k] = v;
    j["num_decoded"] = num_decoded;
    if (!detections2d.empty()) {
        nlohmann::json d = nlohmann::json::array();
        for (const Box2D& b : detections2d)
            d.push_back({{"box", {b.x0, b.y0, b.x1, b.y1}}, {"class_id", b.class_id}, {"score", b.score}});
        j[prompted ? "prompts" : "detections2d"] = d;
    }
    return j.dump(1) + "\n";
}

}  // namespace pro3d
