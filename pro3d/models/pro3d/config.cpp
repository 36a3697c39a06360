// Pro3DConfig: presets, JSON parsing with validation (docs/pro3d.md "Config keys").
#include "pro3d/models/pro3d/config.h"

#include <set>

#include "engine/check.h"

namespace p3d {

namespace {

using json = nlohmann::json;

const std::set<std::string>& pro3d_keys() {
    static const std::set<std::string> k = {"use_prior",      "prompt_classes", "prompt_pe",    "prompt_half_pixel",
                                            "class_token",    "fusion_heads",   "fusion_downsample", "fusion_mlp",
                                            "fusion_mode",    "bev_encoder",    "bev_conv_out", "class_groups",
                                            "link_iou"};
    return k;
}

struct Reader {
    const json& j;
    const std::string& where;
    [[noreturn]] void bad(const std::string& key, const std::string& what) const {
        throw_input(where, ": config key '", key, "': ", what);
    }
    void get(const char* key, bool& out) const {
        if (!j.contains(key)) return;
        if (!j[key].is_boolean()) bad(key, "must be true or false, got " + j[key].dump());
        out = j[key].get<bool>();
    }
    void get(const char* key, int& out) const {
        if (!j.contains(key)) return;
        if (!j[key].is_number_integer()) bad(key, "expected an integer, got " + j[key].dump());
        // range-checked before narrowing (a larger value would otherwise wrap into [1, 2^20])
        const bool neg = !j[key].is_number_unsigned() && j[key].get<int64_t>() < 1;
        if (neg || j[key].get<uint64_t>() > (1u << 20)) bad(key, j[key].dump() + " is not a positive integer <= 2^20");
        out = (int)j[key].get<int64_t>();
    }
    void get(const char* key, double& out) const {
        if (!j.contains(key)) return;
        if (!j[key].is_number()) bad(key, "expected a number, got " + j[key].dump());
        out = j[key].get<double>();
    }
    template <class E>
    void get(const char* key, E& out, std::initializer_list<std::pair<const char*, E>> vals) const {
        if (!j.contains(key)) return;
        std::string all;
        for (const auto& v : vals) {
            if (j[key].is_string() && j[key].get<std::string>() == v.first) {
                out = v.second;
                return;
            }
            all += std::string(all.empty() ? "" : ", ") + v.first;
        }
        bad(key, j[key].dump() + " is not one of " + all);
    }
    std::vector<std::string> names(const json& v, const std::string& key) const {
        if (!v.is_array()) bad(key, "expected an array of class names, got " + v.dump());
        std::vector<std::string> out;
        for (const json& e : v) {
            if (!e.is_string()) bad(key, "class names must be strings, got " + e.dump());
            out.push_back(e.get<std::string>());
        }
        return out;
    }
};

template <class E>
const char* name_of(E v, std::initializer_list<std::pair<const char*, E>> vals) {
    for (const auto& p : vals)
        if (p.second == v) return p.first;
    return "?";
}

const std::initializer_list<std::pair<const char*, PromptPe>> kPe = {{"fourier", PromptPe::fourier},
                                                                     {"linear", PromptPe::linear}};
const std::initializer_list<std::pair<const char*, ClassToken>> kTok = {{"embed", ClassToken::embed},
                                                                        {"id", ClassToken::id}};
const std::initializer_list<std::pair<const char*, FusionMode>> kMode = {{"joint", FusionMode::joint},
                                                                         {"per_prompt", FusionMode::per_prompt}};
const std::initializer_list<std::pair<const char*, BevEncoderKind>> kEnc = {
    {"single_conv", BevEncoderKind::single_conv}, {"resnet_fpn", BevEncoderKind::resnet_fpn}};

}  // namespace

std::vector<int> Pro3DConfig::group_labels() const {
    std::vector<std::string> heads;
    for (const auto& t : bev.tasks)
        for (const auto& n : t) heads.push_back(n);
    std::vector<int> out;
    for (const std::string& c : prompt_classes) {
        int label = -1;
        for (const auto& [g, members] : class_groups)
            for (const std::string& m : members)
                if (m == c)
                    for (size_t h = 0; h < heads.size(); ++h)
                        if (heads[h] == g) label = (int)h;
        out.push_back(label);
    }
    return out;
}

Pro3DConfig Pro3DConfig::preset(const std::string& name) {
    Pro3DConfig c;
    c.bev.use_prior = c.use_prior;
    c.bev.tasks = {{"vehicle"}, {"cyclist"}, {"pedestrian"}};
    c.bev.min_radius = {4, 0.85, 0.175};
    if (name == "pro3d_r101") return c;
    if (name == "pro3d_tiny") {
        BevHeightConfig& b = c.bev;
        b.img_depth = 18;
        b.img_base_width = 8;
        b.img_neck_out = 16;
        b.final_h = 64;
        b.final_w = 128;
        b.x_bound = {0.0, 51.2, 3.2};
        b.y_bound = {-25.6, 25.6, 3.2};
        b.d_bound = {-2.0, 0.0, 12};
        b.height_mid = 16;
        b.context_channels = 8;
        b.dcn_groups = 4;
        b.bev_base = 8;
        b.bev_neck_out = 8;
        b.share_conv = 8;
        b.head_conv = 8;
        b.coder_voxel_size = {0.8, 0.8};
        b.pc_range_xy = {0.0, -25.6};
        b.post_center_range = {0.0, -35.6, -10.0, 61.2, 35.6, 10.0};
        b.max_num = 60;
        b.post_max_size = 20;
        c.fusion_heads = 2;
        c.fusion_mlp = 32;
        c.bev_conv_out = 8;
        return c;
    }
    throw_input("config: unknown preset '", name, "' (have pro3d_r101, pro3d_tiny)");
}

Pro3DConfig Pro3DConfig::from_json(const json& j, const std::string& where) {
    if (!j.is_object()) throw_input(where, ": config must be a JSON object");
    Pro3DConfig c = preset("pro3d_r101");
    if (j.contains("preset")) {
        if (!j["preset"].is_string()) throw_input(where, ": config key 'preset': expected a string");
        const std::string p = j["preset"].get<std::string>();
        if (p != "pro3d_r101" && p != "pro3d_tiny")
            throw_input(where, ": config key 'preset': unknown preset '", p, "' (have pro3d_r101, pro3d_tiny)");
        c = preset(p);
    }
    // BEVHeight keys: over the preset's, validated by BevHeightConfig (unknown keys fail there).
    json bj = c.bev.to_json();
    for (auto it = j.begin(); it != j.end(); ++it)
        if (it.key() != "preset" && !pro3d_keys().count(it.key())) bj[it.key()] = it.value();
    c.bev = BevHeightConfig::from_json(bj, where);

    Reader r{j, where};
    r.get("use_prior", c.use_prior);
    c.bev.use_prior = c.use_prior;  // one value: the BEVHeight key of the same name
    if (j.contains("prompt_classes")) c.prompt_classes = r.names(j["prompt_classes"], "prompt_classes");
    r.get("prompt_pe", c.prompt_pe, kPe);
    r.get("prompt_half_pixel", c.prompt_half_pixel);
    r.get("class_token", c.class_token, kTok);
    r.get("fusion_heads", c.fusion_heads);
    r.get("fusion_downsample", c.fusion_downsample);
    r.get("fusion_mlp", c.fusion_mlp);
    r.get("fusion_mode", c.fusion_mode, kMode);
    r.get("bev_encoder", c.bev_encoder, kEnc);
    r.get("bev_conv_out", c.bev_conv_out);
    if (j.contains("class_groups")) {
        const json& g = j["class_groups"];
        if (!g.is_object()) r.bad("class_groups", "must be an object group -> [prompt classes]");
        c.class_groups.clear();
        for (auto it = g.begin(); it != g.end(); ++it) c.class_groups[it.key()] = r.names(it.value(), "class_groups");
    }
    r.get("link_iou", c.link_iou);

    // validation (reference/p3d_ref/pro3d_model.py check_config)
    const int d = c.d();
    if (c.prompt_pe == PromptPe::fourier && d % 2)
        r.bad("img_neck_out", "d = " + std::to_string(d) + " must be even for Fourier features");
    if (d % c.fusion_downsample || d % c.fusion_heads || (d / c.fusion_downsample) % c.fusion_heads)
        r.bad("fusion_heads", "d = " + std::to_string(d) + " and d / fusion_downsample must be multiples of the heads");
    std::set<std::string> pc(c.prompt_classes.begin(), c.prompt_classes.end());
    if (c.prompt_classes.empty() || pc.size() != c.prompt_classes.size())
        r.bad("prompt_classes", "must be a non-empty list of distinct names");
    std::set<std::string> heads;
    size_t n_heads = 0;
    for (const auto& t : c.bev.tasks)
        for (const auto& n : t) heads.insert(n), ++n_heads;
    if (heads.size() != n_heads) r.bad("tasks", "a class name appears twice");
    for (const auto& [g, members] : c.class_groups) {
        if (!heads.count(g)) r.bad("class_groups", "group '" + g + "' is not a head class of 'tasks'");
        for (const std::string& m : members)
            if (!pc.count(m)) r.bad("class_groups", "'" + m + "' of group '" + g + "' is not a prompt class");
    }
    for (const std::string& p : c.prompt_classes) {
        int n = 0;
        for (const auto& [g, members] : c.class_groups)
            for (const std::string& m : members) n += m == p;
        if (n != 1) r.bad("class_groups", "prompt class '" + p + "' is in " + std::to_string(n) + " groups (needs 1)");
    }
    if (!(c.link_iou >= 0.0 && c.link_iou <= 1.0)) r.bad("link_iou", "must lie in [0, 1]");
    return c;
}

json Pro3DConfig::to_json() const {
    json j = bev.to_json();
    j["use_prior"] = use_prior;
    j["prompt_classes"] = prompt_classes;
    j["prompt_pe"] = name_of(prompt_pe, kPe);
    j["prompt_half_pixel"] = prompt_half_pixel;
    j["class_token"] = name_of(class_token, kTok);
    j["fusion_heads"] = fusion_heads;
    j["fusion_downsample"] = fusion_downsample;
    j["fusion_mlp"] = fusion_mlp;
    j["fusion_mode"] = name_of(fusion_mode, kMode);
    j["bev_encoder"] = name_of(bev_encoder, kEnc);
    j["bev_conv_out"] = bev_conv_out;
    j["class_groups"] = class_groups;
    j["link_iou"] = link_iou;
    return j;
}

}  // namespace p3d
