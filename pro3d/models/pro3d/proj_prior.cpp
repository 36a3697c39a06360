#include "pro3d/models/pro3d/proj_prior.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <sstream>

#include "engine/check.h"
#include "pro3d/models/data/labels.h"
#include "weights_io/json_depth.h"

namespace p3d {

namespace {

double num_key(const nlohmann::json& j, const char* key, const std::string& where) {
    if (!j.is_number()) throw_input(where, ": config key '", key, "': expected a number");
    const double v = j.get<double>();
    if (!std::isfinite(v)) throw_input(where, ": config key '", key, "': must be finite");
    return v;
}

}  // namespace

void ProjPriorConfig::validate(const std::string& where) const {
    for (const std::string& c : classes.prompt_classes) {
        auto it = prior.find(c);
        if (it == prior.end()) throw_input(where, ": config key 'prior': no size prior for prompt class '", c, "'");
        const ProjClassPrior& p = it->second;
        if (!(p.w > 0 && p.l > 0 && p.h > 0 && std::isfinite(p.w) && std::isfinite(p.l) && std::isfinite(p.h)))
            throw_input(where, ": config key 'prior': class '", c, "': w, l, h must be positive");
        if (!std::isfinite(p.yaw)) throw_input(where, ": config key 'prior': class '", c, "': yaw must be finite");
    }
    if (!(max_range > 0)) throw_input(where, ": config key 'max_range': must be > 0");
    if (!std::isfinite(score_threshold)) throw_input(where, ": config key 'score_threshold': must be finite");
}

ProjPriorConfig ProjPriorConfig::from_json(const nlohmann::json& j, const std::string& where) {
    ProjPriorConfig c;
    if (!j.is_object()) throw_input(where, ": baseline config must be a JSON object");
    for (const auto& [k, v] : j.items()) {
        if (k == "prior") {
            if (!v.is_object()) throw_input(where, ": config key 'prior': expected an object of classes");
            for (const auto& [cls, e] : v.items()) {
                auto it = c.prior.find(cls);
                if (it == c.prior.end()) throw_input(where, ": config key 'prior': '", cls, "' is not a prompt class");
                if (!e.is_object()) throw_input(where, ": config key 'prior': class '", cls, "': expected an object");
                for (const auto& [f, x] : e.items()) {
                    const std::string key = "prior." + cls + "." + f;
                    if (f == "w") it->second.w = num_key(x, key.c_str(), where);
                    else if (f == "l") it->second.l = num_key(x, key.c_str(), where);
                    else if (f == "h") it->second.h = num_key(x, key.c_str(), where);
                    else if (f == "yaw") it->second.yaw = num_key(x, key.c_str(), where);
                    else throw_input(where, ": config key '", key, "': unknown (w, l, h, yaw)");
                }
            }
        } else if (k == "yaw_prior") {
            const std::string s = v.is_string() ? v.get<std::string>() : "";
            if (s == "fixed") c.yaw_prior = YawPrior::fixed;
            else if (s == "facing_camera") c.yaw_prior = YawPrior::facing_camera;
            else throw_input(where, ": config key 'yaw_prior': expected \"fixed\" or \"facing_camera\"");
        } else if (k == "max_range") {
            c.max_range = num_key(v, "max_range", where);
        } else if (k == "score_threshold") {
            c.score_threshold = (float)num_key(v, "score_threshold", where);
        } else {
            throw_input(where, ": config key '", k, "': unknown (prior, yaw_prior, max_range, score_threshold)");
        }
    }
    c.validate(where);
    return c;
}

ProjPriorConfig ProjPriorConfig::from_file(const std::string& path) {
    {
        std::ifstream f(path);
        if (!f) throw_input(path, ": cannot open baseline config");
    }
    const std::string text = read_text_file(path);  // size-capped (limits.h)
    nlohmann::json j;
    try {
        check_json_depth(text, path);
        j = nlohmann::json::parse(text);
    } catch (const nlohmann::json::exception& e) {
        throw_input(path, ": not valid JSON: ", e.what());
    }
    return from_json(j, path);
}

bool proj_prior_lift(const Prompt2D& p, const ProjPriorConfig& cfg, const CameraModel& cam, Box3D& out) {
    const std::string& cls = cfg.classes.prompt_classes.at((size_t)p.class_id);
    const ProjClassPrior& pr = cfg.prior.at(cls);
    // 1-2: the bottom-centre pixel's ray and the ground plane (camera frame)
    const double u = 0.5 * ((double)p.x0 + (double)p.x1), v = (double)p.y1;
    const Vec3 r = mat3_apply(mat3_inverse(cam.K), Vec3{u, v, 1.0});
    const Vec3 n{cam.denorm[0], cam.denorm[1], cam.denorm[2]};
    const double nr = vec3_dot(n, r);
    if (!(nr < 0)) return false;  // at or above the horizon: never meets the ground in front
    const double t = -cam.denorm[3] / nr;
    if (!(t > 0) || !std::isfinite(t)) return false;
    const Vec3 g_cam{t * r[0], t * r[1], t * r[2]};
    // 3: ego frame, horizontal viewing direction
    const Vec3 g = mat4_apply_point(cam.cam2lidar, g_cam);
    const Vec3 c = mat4_apply_point(cam.cam2lidar, Vec3{0, 0, 0});
    const double ex = g[0] - c[0], ey = g[1] - c[1], dist = std::hypot(ex, ey);
    if (!(dist > 1e-9) || dist > cfg.max_range) return false;
    const double phi = std::atan2(ey, ex);
    // 4: heading
    const double yaw = cfg.yaw_prior == YawPrior::facing_camera ? phi : pr.yaw;
    // 5: centre = G + s e, s = support distance of the footprint along e
    const double s = 0.5 * pr.l * std::abs(std::cos(yaw - phi)) + 0.5 * pr.w * std::abs(std::sin(yaw - phi));
    out = Box3D{};
    out.x = (float)(g[0] + s * ex / dist);
    out.y = (float)(g[1] + s * ey / dist);
    out.z = (float)g[2];
    out.dx = (float)pr.w;
    out.dy = (float)pr.l;
    out.dz = (float)pr.h;
    out.yaw = (float)yaw;
    out.score = p.score;
    out.label = cfg.classes.group_labels()[(size_t)p.class_id];
    return true;
}

ProjPriorDetector::ProjPriorDetector(const ProjPriorConfig& cfg, CalibFormat fmt)
    : cfg_(cfg), export_(pro3d_label_export(fmt)) {
    cfg_.validate("proj-prior baseline config");
    export_.score_threshold = cfg_.score_threshold;
    for (const auto& t : cfg_.classes.bev.tasks)
        for (const auto& n : t) group_names_.push_back(n);
    glabel_ = cfg_.classes.group_labels();
}

void ProjPriorDetector::run(const CameraModel& cam_in, const std::vector<Prompt2D>& prompts, int img_w, int img_h,
                            Pro3DFrameResult& out, const std::string& where) {
    const auto t0 = std::chrono::steady_clock::now();
    CameraModel cam = cam_in;
    cam.img_w = img_w;
    cam.img_h = img_h;
    out = Pro3DFrameResult{};
    out.prompts = prompts;
    validate_prompts(out.prompts, where + " (prompts)", cfg_.classes.num_classes(), img_w, img_h);
    const int K = (int)out.prompts.size();
    std::vector<float> orig((size_t)K * 4);
    std::vector<int> groups((size_t)K), box_prompt;
    std::vector<Box3D> one(1), kept;
    for (int k = 0; k < K; ++k) {
        const Prompt2D& p = out.prompts[(size_t)k];
        const float o[4] = {p.x0, p.y0, p.x1, p.y1};
        std::copy(o, o + 4, orig.begin() + (size_t)k * 4);
        groups[(size_t)k] = glabel_[(size_t)p.class_id];
        if (!proj_prior_lift(p, cfg_, cam, one[0])) continue;
        out.boxes.push_back(one[0]);
        std::vector<ExportedBox> e = export_boxes(one, group_names_, cam, export_);
        if (e.empty()) continue;
        // the KITTI type from the prompt's (finer) class, as Pro3DDetector's linked boxes
        auto it = export_.class_map.find(cfg_.classes.prompt_classes[(size_t)p.class_id]);
        if (it != export_.class_map.end()) e[0].type = it->second;
        out.exported.push_back(e[0]);
        kept.push_back(e[0].ego);
        box_prompt.push_back(k);
    }
    link_prompts(kept, orig.data(), groups.data(), K, cam.K, cam.lidar2cam, img_w, img_h, cfg_.classes.link_iou,
                 box_prompt.empty() ? nullptr : box_prompt.data(), link_);
    for (size_t i = 0; i < out.exported.size(); ++i) {
        out.prompt_of.push_back(box_prompt[i]);
        out.unsupported.push_back(link_.assign[i] < 0 ? 1 : 0);
        out.iou_2d.push_back(link_.iou_2d[i]);
    }
    for (int k = 0; k < K; ++k)
        if (link_.unlifted[(size_t)k]) out.unlifted.push_back(k);
    out.ms_decode = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace p3d
