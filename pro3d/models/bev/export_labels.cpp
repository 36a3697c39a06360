#include "pro3d/models/bev/export_labels.h"

#include <cmath>
#include <cstdio>

#include "engine/check.h"

namespace p3d {

LabelExportConfig LabelExportConfig::dair() { return LabelExportConfig{}; }

LabelExportConfig LabelExportConfig::rope3d() {
    LabelExportConfig c;
    c.class_map = {{"car", "Car"},     {"van", "Car"},         {"truck", "Bus"},     {"bus", "Bus"},
                   {"pedestrian", "Pedestrian"}, {"bicycle", "Cyclist"}, {"trailer", "Cyclist"},
                   {"motorcycle", "Cyclist"}};
    return c;
}

LabelExportConfig LabelExportConfig::from_json(const nlohmann::json& j, const std::string& where) {
    return from_json(j, where, LabelExportConfig());
}

LabelExportConfig LabelExportConfig::from_json(const nlohmann::json& j, const std::string& where,
                                               const LabelExportConfig& base) {
    LabelExportConfig c = base;
    if (!j.is_object()) throw_input(where, ": label export config must be a JSON object");
    try {
        if (j.contains("score_threshold")) c.score_threshold = j["score_threshold"].get<float>();
        if (j.contains("class_map")) c.class_map = j["class_map"].get<std::map<std::string, std::string>>();
    } catch (const nlohmann::json::exception& e) {
        throw_input(where, ": label export config: ", e.what());
    }
    if (!std::isfinite(c.score_threshold)) throw_input(where, ": 'score_threshold' must be finite");
    return c;
}

std::string py_round4(double v) {
    // glibc's %.4f is correctly rounded from the binary value (as Python's round(v, 4)); the
    // shortest repr of that result is the same digits without trailing zeros ("1.5", "-0.0").
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.4f", v);
    std::string s = buf;
    size_t dot = s.find('.');
    if (dot == std::string::npos) return s;
    size_t last = s.find_last_not_of('0');
    if (last == dot) last = dot + 1;  // keep one decimal: "2.0"
    return s.substr(0, last + 1);
}

static void corners(double l, double w, double h, double yaw, const double c[3], double out[8][3]) {
    const double cl[8] = {l / 2, l / 2, -l / 2, -l / 2, l / 2, l / 2, -l / 2, -l / 2};
    const double cw[8] = {w / 2, -w / 2, -w / 2, w / 2, w / 2, -w / 2, -w / 2, w / 2};
    const double ch[8] = {0, 0, 0, 0, h, h, h, h};
    const double cs = std::cos(yaw), sn = std::sin(yaw);
    for (int i = 0; i < 8; ++i) {
        out[i][0] = cs * cl[i] - sn * cw[i] + c[0];
        out[i][1] = sn * cl[i] + cs * cw[i] + c[1];
        out[i][2] = ch[i] + c[2];
    }
}

void box_corners_ego(const Box3D& b, double out[8][3]) {
    const double c[3] = {b.x, b.y, b.z};
    corners(b.dy, b.dx, b.dz, b.yaw, c, out);  // length box[4] along yaw, width box[3]
}

void box_image_rect(const Box3D& b, const Mat3& K, const Mat4& T, int img_w, int img_h, double out[4]) {
    // the 8 corners with length box[4] along yaw, projected with [K | 0] T_l2c
    double c8[8][3];
    const double bottom[3] = {b.x, b.y, b.z};
    corners(b.dy, b.dx, b.dz, b.yaw, bottom, c8);
    double umin = INFINITY, vmin = INFINITY, umax = -INFINITY, vmax = -INFINITY;
    for (int i = 0; i < 8; ++i) {
        Vec3 pc = mat4_apply_point(T, {c8[i][0], c8[i][1], c8[i][2]});
        Vec3 q = mat3_apply(K, pc);
        const double u = q[0] / q[2], v = q[1] / q[2];  // no behind-camera handling (as the reference)
        umin = std::min(umin, u);
        umax = std::max(umax, u);
        vmin = std::min(vmin, v);
        vmax = std::max(vmax, v);
    }
    out[0] = std::max(umin, 0.0);
    out[1] = std::max(vmin, 0.0);
    out[2] = std::min(umax, (double)img_w);
    out[3] = std::min(vmax, (double)img_h);
}

std::vector<ExportedBox> export_boxes(const std::vector<Box3D>& boxes, const std::vector<std::string>& names,
                                      const CameraModel& cam, const LabelExportConfig& cfg) {
    std::vector<ExportedBox> out;
    export_boxes(boxes, names, cam, cfg, out);
    return out;
}

void export_boxes(const std::vector<Box3D>& boxes, const std::vector<std::string>& names, const CameraModel& cam,
                  const LabelExportConfig& cfg, std::vector<ExportedBox>& out) {
    size_t n = 0;
    const Mat4& T = cam.lidar2cam;
    for (const Box3D& b : boxes) {
        P3D_CHECK(b.label >= 0 && b.label < (int)names.size(), "box label ", b.label, " has no class name");
        auto it = cfg.class_map.find(names[b.label]);
        if (!(b.score > cfg.score_threshold) || it == cfg.class_map.end()) continue;
        const float vals[8] = {b.x, b.y, b.z, b.dx, b.dy, b.dz, b.yaw, b.score};
        bool finite = true;
        for (float v : vals) finite = finite && std::isfinite(v);
        if (!finite) continue;
        if (n == out.size()) out.emplace_back();
        ExportedBox& e = out[n++];
        e.type.assign(it->second);
        e.score = b.score;
        e.ego = b;
        // result2kitti: w, l, h = box[4], box[3], box[5]
        const double w = b.dy, l = b.dx, h = b.dz, yaw = b.yaw;
        const double bottom[3] = {b.x, b.y, b.z};
        Vec3 bc = mat4_apply_point(T, {bottom[0], bottom[1], bottom[2]});
        // alpha from the heading (corner 0 - corner 3) in the camera frame; lengths do not matter
        double c8[8][3];
        corners(l, w, h, yaw, bottom, c8);
        Vec3 c0 = mat4_apply_point(T, {c8[0][0], c8[0][1], c8[0][2]});
        Vec3 c3 = mat4_apply_point(T, {c8[3][0], c8[3][1], c8[3][2]});
        const double yaw_cam = std::atan2(-(c0[2] - c3[2]), c0[0] - c3[0]);
        double alpha = yaw_cam - std::atan2(bc[0], bc[2]);
        if (alpha > M_PI) alpha -= 2.0 * M_PI;
        if (alpha <= -M_PI) alpha += 2.0 * M_PI;
        double an = std::atan(std::tan(alpha));
        if (std::cos(alpha) < 0) an += M_PI;
        e.alpha = an;
        e.ry = 0.5 * M_PI - yaw;
        double r[4];
        box_image_rect(b, cam.K, T, cam.img_w, cam.img_h, r);
        e.x1 = r[0];
        e.y1 = r[1];
        e.x2 = r[2];
        e.y2 = r[3];
        e.cam_x = bc[0];
        e.cam_y = bc[1];
        e.cam_z = bc[2];
        e.h = h;
        e.w = l;  // physical width = box[3]
        e.l = w;  // physical length = box[4]
    }
    out.resize(n);
}

std::string kitti_label_text(const std::vector<ExportedBox>& boxes) {
    std::string s;
    for (const ExportedBox& e : boxes) {
        const double v[13] = {e.alpha, e.x1, e.y1, e.x2, e.y2, e.h, e.w, e.l, e.cam_x, e.cam_y, e.cam_z, e.ry,
                              (double)e.score};
        s += e.type + " 0 0";
        for (double x : v) s.append(" ").append(py_round4(x));
        s += "\n";
    }
    return s;
}

nlohmann::json detections_json(const std::vector<ExportedBox>& boxes) {
    nlohmann::json objs = nlohmann::json::array();
    for (const ExportedBox& e : boxes) {
        objs.push_back({{"class", e.type},
                        {"score", e.score},
                        {"ego", {{"x", e.ego.x}, {"y", e.ego.y}, {"z", e.ego.z}, {"w", e.ego.dx}, {"l", e.ego.dy},
                                 {"h", e.ego.dz}, {"yaw", e.ego.yaw}, {"label", e.ego.label}}},
                        {"camera", {{"x", e.cam_x}, {"y", e.cam_y}, {"z", e.cam_z}, {"h", e.h}, {"w", e.w},
                                    {"l", e.l}, {"ry", e.ry}, {"alpha", e.alpha},
                                    {"box2d", {e.x1, e.y1, e.x2, e.y2}}}}});
    }
    return {{"objects", objs}};
}

}  // namespace p3d
