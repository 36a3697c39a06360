#include "pro3d/models/dino/config.h"

#include <cmath>

#include "engine/check.h"

namespace p3d::dino {

namespace {

const nlohmann::json& need(const nlohmann::json& j, const char* key, const std::string& src) {
    if (!j.contains(key)) throw_input(src, ": DINO config: missing key '", key, "'");
    return j[key];
}

int get_int(const nlohmann::json& j, const char* key, const std::string& src, int lo, int hi) {
    const nlohmann::json& v = need(j, key, src);
    if (!v.is_number_integer()) throw_input(src, ": DINO config: '", key, "' must be an integer");
    int64_t x = v.get<int64_t>();
    if (x < lo || x > hi) throw_input(src, ": DINO config: '", key, "' = ", x, " is outside [", lo, ", ", hi, "]");
    return (int)x;
}

float get_float(const nlohmann::json& j, const char* key, const std::string& src) {
    const nlohmann::json& v = need(j, key, src);
    if (!v.is_number()) throw_input(src, ": DINO config: '", key, "' must be a number");
    double x = v.get<double>();
    if (!std::isfinite(x)) throw_input(src, ": DINO config: '", key, "' is not finite");
    return (float)x;
}

std::array<float, 3> get_rgb(const nlohmann::json& j, const char* key, const std::string& src, bool positive) {
    const nlohmann::json& v = need(j, key, src);
    if (!v.is_array() || v.size() != 3) throw_input(src, ": DINO config: '", key, "' must be a list of 3 numbers");
    std::array<float, 3> out{};
    for (int i = 0; i < 3; ++i) {
        if (!v[i].is_number()) throw_input(src, ": DINO config: '", key, "' must be a list of 3 numbers");
        double x = v[i].get<double>();
        if (!std::isfinite(x) || (positive && !(x > 0)))
            throw_input(src, ": DINO config: '", key, "'[", i, "] = ", x, positive ? " must be finite and > 0" : " must be finite");
        out[i] = (float)x;
    }
    return out;
}

bool get_bool(const nlohmann::json& j, const char* key, const std::string& src) {
    const nlohmann::json& v = need(j, key, src);
    if (!v.is_boolean()) throw_input(src, ": DINO config: '", key, "' must be true or false");
    return v.get<bool>();
}

}  // namespace

VitConfig VitConfig::from_json(const nlohmann::json& j, const std::string& src) {
    if (!j.is_object()) throw_input(src, ": DINO config must be a JSON object");
    VitConfig c;
    c.patch = get_int(j, "vit_patch", src, 2, 64);
    if (c.patch & (c.patch - 1)) throw_input(src, ": DINO config: 'vit_patch' = ", c.patch, " must be a power of two");
    c.dim = get_int(j, "vit_dim", src, 4, 16384);
    c.depth = get_int(j, "vit_depth", src, 0, 128);
    c.heads = get_int(j, "vit_heads", src, 1, 1024);
    c.mlp_dim = get_int(j, "vit_mlp_dim", src, 1, 1 << 18);
    c.pretrain_grid = get_int(j, "vit_pretrain_grid", src, 1, 1024);
    c.use_cls_token = get_bool(j, "vit_use_cls_token", src);
    c.final_norm = get_bool(j, "vit_final_norm", src);
    c.sfp_channels = get_int(j, "vit_sfp_channels", src, 1, 65536);
    const nlohmann::json& tb = need(j, "vit_top_block", src);
    if (!tb.is_string() || (tb.get<std::string>() != "maxpool" && tb.get<std::string>() != "none"))
        throw_input(src, ": DINO config: 'vit_top_block' must be \"maxpool\" or \"none\"");
    c.top_maxpool = tb.get<std::string>() == "maxpool";
    const nlohmann::json& sf = need(j, "vit_scale_factors", src);
    if (!sf.is_array() || sf.empty() || sf.size() > 4)
        throw_input(src, ": DINO config: 'vit_scale_factors' must be a list of 1..4 numbers");
    c.scale_factors.clear();
    for (const auto& v : sf) {
        const double x = v.is_number() ? v.get<double>() : -1.0;
        if (x != 4.0 && x != 2.0 && x != 1.0 && x != 0.5)
            throw_input(src, ": DINO config: 'vit_scale_factors' entries must be 4, 2, 1 or 0.5");
        if (!c.scale_factors.empty() && x >= c.scale_factors.back())
            throw_input(src, ": DINO config: 'vit_scale_factors' must be strictly decreasing");
        c.scale_factors.push_back((float)x);
    }
    if (c.dim % c.heads) throw_input(src, ": DINO config: vit_dim ", c.dim, " is not divisible by vit_heads ", c.heads);
    if (c.scale_factors.front() == 4.f && c.dim % 4)
        throw_input(src, ": DINO config: vit_dim ", c.dim, " must be divisible by 4 for scale factor 4");
    if (c.scale_factors.front() == 2.f && c.dim % 2)
        throw_input(src, ": DINO config: vit_dim ", c.dim, " must be even for scale factor 2");
    return c;
}

DinoConfig DinoConfig::from_json(const nlohmann::json& j, const std::string& src) {
    if (!j.is_object()) throw_input(src, ": DINO config must be a JSON object");
    DinoConfig c;
    c.num_classes = get_int(j, "num_classes", src, 1, 100000);
    c.d_model = get_int(j, "d_model", src, 2, 65536);
    c.nheads = get_int(j, "nheads", src, 1, 1024);
    c.num_levels = get_int(j, "num_levels", src, 1, 8);
    c.enc_points = get_int(j, "enc_points", src, 1, 64);
    c.dec_points = get_int(j, "dec_points", src, 1, 64);
    c.enc_layers = get_int(j, "enc_layers", src, 0, 64);
    c.dec_layers = get_int(j, "dec_layers", src, 1, 64);
    c.dim_feedforward = get_int(j, "dim_feedforward", src, 1, 1 << 20);
    c.num_queries = get_int(j, "num_queries", src, 1, 1 << 20);
    c.num_select = get_int(j, "num_select", src, 1, 1 << 24);
    if (j.contains("backbone")) {
        const nlohmann::json& b = j["backbone"];
        if (!b.is_string() || (b.get<std::string>() != "resnet" && b.get<std::string>() != "vit"))
            throw_input(src, ": DINO config: 'backbone' must be \"resnet\" or \"vit\"");
        c.backbone = b.get<std::string>();
    }
    const bool resnet = !c.is_vit();
    if (c.is_vit()) c.vit = VitConfig::from_json(j, src);
    if (resnet || j.contains("backbone_depth")) c.backbone_depth = get_int(j, "backbone_depth", src, 18, 152);
    if (resnet || j.contains("backbone_width")) c.backbone_width = get_int(j, "backbone_width", src, 1, 4096);
    c.gn_groups = get_int(j, "gn_groups", src, 1, 65536);
    c.pe_temperature = get_float(j, "pe_temperature", src);
    c.dn_labelbook_size = get_int(j, "dn_labelbook_size", src, 0, 1 << 20);
    c.resize_short = get_int(j, "resize_short", src, 1, 1 << 15);
    c.resize_max = get_int(j, "resize_max", src, -1, 1 << 15);
    c.mean = get_rgb(j, "mean", src, false);
    c.std = get_rgb(j, "std", src, true);
    if (j.contains("resize")) {
        const nlohmann::json& r = j["resize"];
        if (!r.is_string() || (r.get<std::string>() != "pil_bilinear" && r.get<std::string>() != "cv_linear"))
            throw_input(src, ": DINO config: 'resize' must be \"pil_bilinear\" or \"cv_linear\"");
        c.resize = r.get<std::string>();
    }
    if (resnet || j.contains("return_interm_indices")) {
        const nlohmann::json& ri = need(j, "return_interm_indices", src);
        if (!ri.is_array() || ri.empty() || ri.size() > 4)
            throw_input(src, ": DINO config: 'return_interm_indices' must be a list of 1..4 stage indices");
        c.return_interm_indices.clear();
        for (const auto& v : ri) {
            if (!v.is_number_integer() || v.get<int64_t>() < 0 || v.get<int64_t>() > 3)
                throw_input(src, ": DINO config: 'return_interm_indices' entries must be integers in [0, 3]");
            int s = (int)v.get<int64_t>();
            if (!c.return_interm_indices.empty() && s <= c.return_interm_indices.back())
                throw_input(src, ": DINO config: 'return_interm_indices' must be strictly increasing");
            c.return_interm_indices.push_back(s);
        }
    }
    if (!(c.pe_temperature > 0)) throw_input(src, ": DINO config: 'pe_temperature' must be > 0");
    if (c.d_model % c.nheads) throw_input(src, ": DINO config: d_model ", c.d_model, " is not divisible by nheads ", c.nheads);
    if (c.d_model % 2) throw_input(src, ": DINO config: d_model ", c.d_model, " must be even (sine embedding)");
    if (c.d_model % c.gn_groups) throw_input(src, ": DINO config: d_model ", c.d_model, " is not divisible by gn_groups ", c.gn_groups);
    if (c.num_levels < c.backbone_levels())
        throw_input(src, ": DINO config: num_levels ", c.num_levels, " < number of backbone ",
                    c.is_vit() ? "pyramid levels " : "stages ", c.backbone_levels());
    static const int depths[] = {18, 34, 50, 101, 152};
    bool ok = false;
    for (int d : depths) ok = ok || d == c.backbone_depth;
    if (!ok) throw_input(src, ": DINO config: backbone_depth ", c.backbone_depth, " is not one of 18, 34, 50, 101, 152");
    if ((int64_t)c.num_select > (int64_t)c.num_queries * c.num_classes)
        throw_input(src, ": DINO config: num_select ", c.num_select, " > num_queries * num_classes");
    if (j.contains("class_names")) {
        const nlohmann::json& n = j["class_names"];
        if (!n.is_array() || (int)n.size() != c.num_classes)
            throw_input(src, ": DINO config: 'class_names' must be a list of num_classes = ", c.num_classes, " strings");
        for (const auto& s : n) {
            if (!s.is_string()) throw_input(src, ": DINO config: 'class_names' entries must be strings");
            c.class_names.push_back(s.get<std::string>());
        }
    }
    return c;
}

std::string DinoConfig::class_name(int c) const {
    if (c >= 0 && c < (int)class_names.size()) return class_names[(size_t)c];
    return std::to_string(c);
}

}  // namespace p3d::dino
