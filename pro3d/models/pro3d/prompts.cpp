#include "pro3d/models/pro3d/prompts.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "engine/check.h"
#include "pro3d/models/data/labels.h"
#include "weights_io/json_depth.h"

namespace p3d {

void validate_prompts(std::vector<Prompt2D>& ps, const std::string& where, int num_classes, int img_w, int img_h) {
    if ((int)ps.size() > kMaxPrompts)
        throw_input(where, ": ", ps.size(), " prompts, more than the limit of ", kMaxPrompts);
    for (size_t i = 0; i < ps.size(); ++i) {
        Prompt2D& p = ps[i];
        const float v[5] = {p.x0, p.y0, p.x1, p.y1, p.score};
        for (float x : v)
            if (!std::isfinite(x)) throw_input(where, ": prompt ", i, ": non-finite number");
        if (!(p.x1 > p.x0 && p.y1 > p.y0))
            throw_input(where, ": prompt ", i, ": box [", p.x0, ", ", p.y0, ", ", p.x1, ", ", p.y1,
                        "] has zero or negative size (need x1 > x0 and y1 > y0)");
        if (p.score < 0 || p.score > 1) throw_input(where, ": prompt ", i, ": score ", p.score, " outside [0, 1]");
        if (p.class_id < 0 || p.class_id >= num_classes)
            throw_input(where, ": prompt ", i, ": class id ", p.class_id, " outside [0, ", num_classes, ")");
        const float cx0 = std::max(p.x0, 0.f), cy0 = std::max(p.y0, 0.f);
        const float cx1 = std::min(p.x1, (float)img_w), cy1 = std::min(p.y1, (float)img_h);
        if (!(cx1 > cx0 && cy1 > cy0))
            throw_input(where, ": prompt ", i, ": box [", p.x0, ", ", p.y0, ", ", p.x1, ", ", p.y1,
                        "] lies outside the ", img_w, "x", img_h, " image");
        p.x0 = cx0, p.y0 = cy0, p.x1 = cx1, p.y1 = cy1;
    }
}

std::vector<Prompt2D> parse_prompts_json(const std::string& text, const std::string& where,
                                         const std::vector<std::string>& classes, int img_w, int img_h) {
    nlohmann::json j;
    try {
        check_json_depth(text, where);
        j = nlohmann::json::parse(text);
    } catch (const nlohmann::json::exception& e) {
        throw_input(where, ": not valid JSON (", e.what(), ")");
    }
    const nlohmann::json* arr = &j;
    if (j.is_object()) {
        if (!j.contains("detections")) throw_input(where, ": expected key 'detections' (or a JSON array)");
        arr = &j["detections"];
    }
    if (!arr->is_array()) throw_input(where, ": 'detections' must be an array");
    if ((int)arr->size() > kMaxPrompts)
        throw_input(where, ": ", arr->size(), " prompts, more than the limit of ", kMaxPrompts);
    std::vector<Prompt2D> out;
    for (size_t i = 0; i < arr->size(); ++i) {
        const nlohmann::json& d = (*arr)[i];
        if (!d.is_object()) throw_input(where, ": prompt ", i, ": expected an object");
        if (!d.contains("box")) throw_input(where, ": prompt ", i, ": missing key 'box'");
        const nlohmann::json& b = d["box"];
        if (!b.is_array() || b.size() != 4) throw_input(where, ": prompt ", i, ": 'box' must be [x0, y0, x1, y1]");
        Prompt2D p;
        float* v[4] = {&p.x0, &p.y0, &p.x1, &p.y1};
        for (int k = 0; k < 4; ++k) {
            if (!b[(size_t)k].is_number()) throw_input(where, ": prompt ", i, ": box values must be numbers");
            *v[k] = b[(size_t)k].get<float>();
        }
        if (d.contains("class_name")) {
            if (!d["class_name"].is_string()) throw_input(where, ": prompt ", i, ": 'class_name' must be a string");
            const std::string name = d["class_name"].get<std::string>();
            auto it = std::find(classes.begin(), classes.end(), name);
            if (it == classes.end()) {
                std::string have;
                for (const std::string& c : classes) have.append(have.empty() ? "" : ", ").append(c);
                throw_input(where, ": prompt ", i, ": unknown class '", name, "' (the model knows: ", have, ")");
            }
            p.class_id = (int)(it - classes.begin());
        } else if (d.contains("class_id")) {
            if (!d["class_id"].is_number_integer()) throw_input(where, ": prompt ", i, ": 'class_id' must be an integer");
            const long long c = d["class_id"].get<long long>();
            if (c < 0 || c >= (long long)classes.size())
                throw_input(where, ": prompt ", i, ": class id ", c, " outside [0, ", classes.size(), ")");
            p.class_id = (int)c;
        } else {
            throw_input(where, ": prompt ", i, ": missing key 'class_name' or 'class_id'");
        }
        if (d.contains("score")) {
            if (!d["score"].is_number()) throw_input(where, ": prompt ", i, ": 'score' must be a number");
            p.score = d["score"].get<float>();
        }
        out.push_back(p);
    }
    validate_prompts(out, where, (int)classes.size(), img_w, img_h);
    return out;
}

std::vector<Prompt2D> read_prompts_json(const std::string& path, const std::vector<std::string>& classes, int img_w,
                                        int img_h) {
    {
        std::ifstream f(path, std::ios::binary);
        if (!f) throw_input(path, ": cannot open the prompts file");
    }
    return parse_prompts_json(read_text_file(path), path, classes, img_w, img_h);  // size-capped (limits.h)
}

}  // namespace p3d
