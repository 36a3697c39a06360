// BevHeightConfig: presets, JSON parsing with validation, and the geometry half's views.
#include <cmath>
#include <limits>
#include <set>

#include "engine/check.h"
#include "pro3d/models/bev/model.h"

namespace p3d {

namespace {

using json = nlohmann::json;

struct Reader {
    const json& j;
    const std::string& where;
    [[noreturn]] void bad(const std::string& key, const std::string& what) const {
        throw_input(where, ": config key '", key, "': ", what);
    }
    double num(const json& v, const std::string& key) const {
        if (!v.is_number()) bad(key, "expected a number, got " + v.dump());
        const double d = v.get<double>();
        if (!std::isfinite(d)) bad(key, "not a finite number");
        return d;
    }
    // An integer that fits an int (a larger one would otherwise wrap into the valid range).
    int integer(const json& v, const std::string& key) const {
        if (!v.is_number_integer()) bad(key, "expected an integer, got " + v.dump());
        if (v.is_number_unsigned() ? v.get<uint64_t>() > (uint64_t)std::numeric_limits<int>::max()
                                   : (v.get<int64_t>() > std::numeric_limits<int>::max() ||
                                      v.get<int64_t>() < std::numeric_limits<int>::min()))
            bad(key, v.dump() + " is out of range");
        return (int)v.get<int64_t>();
    }
    void get(const std::string& key, int& out) const {
        if (j.contains(key)) out = integer(j[key], key);
    }
    void get(const std::string& key, bool& out) const {
        if (!j.contains(key)) return;
        if (!j[key].is_boolean()) bad(key, "must be true or false, got " + j[key].dump());
        out = j[key].get<bool>();
    }
    void get(const std::string& key, double& out) const {
        if (j.contains(key)) out = num(j[key], key);
    }
    template <size_t N>
    void get(const std::string& key, std::array<double, N>& out) const {
        if (!j.contains(key)) return;
        const json& v = j[key];
        if (!v.is_array() || v.size() != N) bad(key, "expected " + std::to_string(N) + " numbers, got " + v.dump());
        for (size_t i = 0; i < N; ++i) out[i] = num(v[i], key);
    }
    void get(const std::string& key, std::vector<double>& out) const {
        if (!j.contains(key)) return;
        const json& v = j[key];
        if (!v.is_array() || v.empty()) bad(key, "expected a non-empty array of numbers, got " + v.dump());
        out.clear();
        for (const json& e : v) out.push_back(num(e, key));
    }
    void get(const std::string& key, std::vector<int>& out) const {
        if (!j.contains(key)) return;
        const json& v = j[key];
        if (!v.is_array() || v.empty()) bad(key, "expected a non-empty array of integers, got " + v.dump());
        out.clear();
        for (const json& e : v) out.push_back(integer(e, key));
    }
    void get(const std::string& key, std::vector<std::vector<std::string>>& out) const {
        if (!j.contains(key)) return;
        const json& v = j[key];
        if (!v.is_array() || v.empty()) bad(key, "expected a non-empty array of class-name lists");
        out.clear();
        for (const json& t : v) {
            if (!t.is_array() || t.empty()) bad(key, "every task must be a non-empty array of class names");
            std::vector<std::string> names;
            for (const json& n : t) {
                if (!n.is_string()) bad(key, "class names must be strings, got " + n.dump());
                names.push_back(n.get<std::string>());
            }
            out.push_back(names);
        }
    }
};

const std::set<std::string>& known_keys() {
    static const std::set<std::string> k = {
        "preset", "img_depth", "img_base_width", "img_neck_strides", "img_neck_out", "final_h", "final_w",
        "downsample", "x_bound", "y_bound", "z_bound", "d_bound", "height_mid", "context_channels",
        "dcn_groups", "bev_blocks", "bev_strides", "bev_base", "bev_neck_strides", "bev_neck_out",
        "share_conv", "head_conv", "tasks", "pc_range_xy", "coder_voxel_size", "out_size_factor",
        "post_center_range", "max_num", "score_threshold", "min_radius", "post_max_size", "use_prior"};
    return k;
}

// Cells of a [lo, hi, step] bound, truncated as int((hi - lo) / step) in the reference. Saturated:
// a quotient beyond +-1e9 (or NaN) gives INT_MAX / INT_MIN, which the range check refuses, instead
// of an out-of-range float -> int conversion.
int count_of(const std::array<double, 3>& b) {
    const double n = (b[1] - b[0]) / b[2];
    if (!(n > -1e9 && n < 1e9)) return n > 0 ? std::numeric_limits<int>::max() : std::numeric_limits<int>::min();
    return (int)n;
}

}  // namespace

int BevHeightConfig::bev_x() const { return count_of(x_bound); }
int BevHeightConfig::bev_y() const { return count_of(y_bound); }

int BevHeightConfig::img_channels(int level) const {
    const int exp = img_depth >= 50 ? 4 : 1;
    return img_base_width * exp * (1 << level);
}

BevHeightConfig BevHeightConfig::preset(const std::string& name) {
    BevHeightConfig c;
    if (name == "r101_256x256") return c;
    if (name == "r50_128x128") {
        c.img_depth = 50;
        c.x_bound = {0.0, 102.4, 0.8};
        c.y_bound = {-51.2, 51.2, 0.8};
        c.coder_voxel_size = {0.2, 0.2};
        return c;
    }
    throw_input("config: unknown preset '", name, "' (have r101_256x256, r50_128x128)");
}

BevHeightConfig BevHeightConfig::from_json(const nlohmann::json& j, const std::string& where) {
    if (!j.is_object()) throw_input(where, ": config must be a JSON object");
    for (auto it = j.begin(); it != j.end(); ++it)
        if (!known_keys().count(it.key())) throw_input(where, ": config key '", it.key(), "': unknown key");
    BevHeightConfig c;
    if (j.contains("preset")) {
        if (!j["preset"].is_string()) throw_input(where, ": config key 'preset': expected a string");
        const std::string p = j["preset"].get<std::string>();
        if (p != "r101_256x256" && p != "r50_128x128")
            throw_input(where, ": config key 'preset': unknown preset '", p, "' (have r101_256x256, r50_128x128)");
        c = preset(p);
    }
    Reader r{j, where};
    r.get("img_depth", c.img_depth);
    r.get("img_base_width", c.img_base_width);
    r.get("img_neck_strides", c.img_neck_strides);
    r.get("img_neck_out", c.img_neck_out);
    r.get("final_h", c.final_h);
    r.get("final_w", c.final_w);
    r.get("downsample", c.downsample);
    r.get("x_bound", c.x_bound);
    r.get("y_bound", c.y_bound);
    r.get("z_bound", c.z_bound);
    r.get("d_bound", c.d_bound);
    r.get("height_mid", c.height_mid);
    r.get("context_channels", c.context_channels);
    r.get("dcn_groups", c.dcn_groups);
    r.get("bev_blocks", c.bev_blocks);
    r.get("bev_strides", c.bev_strides);
    r.get("bev_base", c.bev_base);
    r.get("bev_neck_strides", c.bev_neck_strides);
    r.get("bev_neck_out", c.bev_neck_out);
    r.get("share_conv", c.share_conv);
    r.get("head_conv", c.head_conv);
    r.get("tasks", c.tasks);
    r.get("pc_range_xy", c.pc_range_xy);
    r.get("coder_voxel_size", c.coder_voxel_size);
    r.get("out_size_factor", c.out_size_factor);
    r.get("post_center_range", c.post_center_range);
    r.get("max_num", c.max_num);
    r.get("score_threshold", c.score_threshold);
    r.get("min_radius", c.min_radius);
    r.get("post_max_size", c.post_max_size);
    r.get("use_prior", c.use_prior);

    // validation
    auto pos = [&](const char* key, int v, int hi = 1 << 20) {
        if (v <= 0 || v > hi) r.bad(key, "must be in [1, " + std::to_string(hi) + "], got " + std::to_string(v));
    };
    if (c.img_depth != 18 && c.img_depth != 34 && c.img_depth != 50 && c.img_depth != 101 && c.img_depth != 152)
        r.bad("img_depth", "must be 18, 34, 50, 101 or 152, got " + std::to_string(c.img_depth));
    pos("img_base_width", c.img_base_width, 4096);
    pos("img_neck_out", c.img_neck_out, 8192);
    if (c.img_neck_strides.size() != 4) r.bad("img_neck_strides", "needs 4 levels (C2..C5)");
    for (double s : c.img_neck_strides) {
        const bool ok = s >= 1 ? std::fabs(s - std::round(s)) < 1e-9
                               : (s > 0 && std::fabs(1 / s - std::round(1 / s)) < 1e-6);
        if (!ok) r.bad("img_neck_strides", "each stride must be an integer >= 1 or 1/integer");
    }
    pos("final_h", c.final_h, 1 << 15);
    pos("final_w", c.final_w, 1 << 15);
    pos("downsample", c.downsample, 1024);
    if (c.final_h % c.downsample || c.final_w % c.downsample || c.final_h % 32 || c.final_w % 32)
        r.bad("final_h", "final_h and final_w must be multiples of 32 and of downsample");
    const std::array<double, 3>* bounds[3] = {&c.x_bound, &c.y_bound, &c.z_bound};
    const char* bnames[3] = {"x_bound", "y_bound", "z_bound"};
    for (int i = 0; i < 3; ++i) {
        const auto& b = *bounds[i];
        if (!(b[2] > 0) || !(b[1] > b[0]) || count_of(b) < 1 || count_of(b) > 4096)
            r.bad(bnames[i], "needs lo < hi, step > 0 and 1..4096 cells");
    }
    if (!(c.d_bound[1] > c.d_bound[0]) || c.d_bound[2] < 1 || c.d_bound[2] > 1024 ||
        c.d_bound[2] != std::floor(c.d_bound[2]))
        r.bad("d_bound", "needs dmin < dmax and an integer bin count in [1, 1024]");
    pos("height_mid", c.height_mid, 8192);
    pos("context_channels", c.context_channels, 8192);
    pos("dcn_groups", c.dcn_groups, 1024);
    if (c.height_mid % c.dcn_groups) r.bad("dcn_groups", "must divide height_mid");
    if (c.bev_blocks.size() > 16) r.bad("bev_blocks", "at most 16 stages");
    if (c.bev_blocks.size() != c.bev_strides.size()) r.bad("bev_strides", "needs one stride per bev_blocks entry");
    for (int b : c.bev_blocks) pos("bev_blocks", b, 64);
    for (int s : c.bev_strides)
        if (s != 1 && s != 2) r.bad("bev_strides", "strides must be 1 or 2");
    pos("bev_base", c.bev_base, 8192);
    if (c.bev_neck_strides.size() != c.bev_blocks.size() + 1)
        r.bad("bev_neck_strides", "needs 1 + len(bev_blocks) levels (BEV input + each stage)");
    for (double s : c.bev_neck_strides)
        if (s < 1 || std::fabs(s - std::round(s)) > 1e-9) r.bad("bev_neck_strides", "strides must be integers >= 1");
    pos("bev_neck_out", c.bev_neck_out, 8192);
    pos("share_conv", c.share_conv, 8192);
    pos("head_conv", c.head_conv, 8192);
    if ((int)c.tasks.size() > kMaxTasks) r.bad("tasks", "at most " + std::to_string(kMaxTasks) + " tasks");
    if (c.min_radius.size() != c.tasks.size()) r.bad("min_radius", "needs one radius per task");
    for (double v : c.min_radius)
        if (v < 0) r.bad("min_radius", "must be >= 0");
    pos("out_size_factor", c.out_size_factor, 1024);
    pos("max_num", c.max_num, 1 << 20);
    pos("post_max_size", c.post_max_size, 1 << 20);
    if (!(c.coder_voxel_size[0] > 0 && c.coder_voxel_size[1] > 0)) r.bad("coder_voxel_size", "must be > 0");
    if (!(c.score_threshold >= 0 && c.score_threshold < 1)) r.bad("score_threshold", "must be in [0, 1)");
    for (int i = 0; i < 3; ++i)
        if (!(c.post_center_range[i] <= c.post_center_range[i + 3])) r.bad("post_center_range", "needs min <= max");
    // every BEV neck level must land on the BEV size (trunk stride 2 stem, then stage strides)
    int stride = 2;
    for (size_t s = 0; s < c.bev_blocks.size(); ++s) {
        stride *= c.bev_strides[s];
        if ((int)std::lround(c.bev_neck_strides[s + 1]) != stride)
            r.bad("bev_neck_strides", "level " + std::to_string(s + 1) + " must be " + std::to_string(stride) +
                                          " (the trunk stride of stage " + std::to_string(s + 1) + ")");
    }
    if (std::lround(c.bev_neck_strides[0]) != 1) r.bad("bev_neck_strides", "level 0 (the BEV input) must be 1");
    if (c.bev_x() % stride || c.bev_y() % stride)
        r.bad("x_bound", "BEV size " + std::to_string(c.bev_y()) + "x" + std::to_string(c.bev_x()) +
                             " must be a multiple of the trunk stride " + std::to_string(stride));
    // image neck levels must meet at the feature stride
    for (int l = 0; l < 4; ++l) {
        const double s = c.img_neck_strides[l];
        const int level_stride = 4 << l;
        const double out_stride = level_stride / s;
        if (std::fabs(out_stride - c.downsample) > 1e-6)
            r.bad("img_neck_strides", "level " + std::to_string(l) + " (stride " + std::to_string(level_stride) +
                                          ") does not reach downsample " + std::to_string(c.downsample));
    }
    return c;
}

nlohmann::json BevHeightConfig::to_json() const {
    json j;
    j["img_depth"] = img_depth;
    j["img_base_width"] = img_base_width;
    j["img_neck_strides"] = img_neck_strides;
    j["img_neck_out"] = img_neck_out;
    j["final_h"] = final_h;
    j["final_w"] = final_w;
    j["downsample"] = downsample;
    j["x_bound"] = x_bound;
    j["y_bound"] = y_bound;
    j["z_bound"] = z_bound;
    j["d_bound"] = d_bound;
    j["height_mid"] = height_mid;
    j["context_channels"] = context_channels;
    j["dcn_groups"] = dcn_groups;
    j["bev_blocks"] = bev_blocks;
    j["bev_strides"] = bev_strides;
    j["bev_base"] = bev_base;
    j["bev_neck_strides"] = bev_neck_strides;
    j["bev_neck_out"] = bev_neck_out;
    j["share_conv"] = share_conv;
    j["head_conv"] = head_conv;
    j["tasks"] = tasks;
    j["pc_range_xy"] = pc_range_xy;
    j["coder_voxel_size"] = coder_voxel_size;
    j["out_size_factor"] = out_size_factor;
    j["post_center_range"] = post_center_range;
    j["max_num"] = max_num;
    j["score_threshold"] = score_threshold;
    j["min_radius"] = min_radius;
    j["post_max_size"] = post_max_size;
    j["use_prior"] = use_prior;
    return j;
}

BevGridConfig BevHeightConfig::grid() const {
    BevGridConfig g;
    g.x_bound = x_bound;
    g.y_bound = y_bound;
    g.z_bound = z_bound;
    g.d_bound = d_bound;
    g.final_h = final_h;
    g.final_w = final_w;
    g.downsample = downsample;
    return g;
}

DecodeConfig BevHeightConfig::decode() const {
    DecodeConfig d;
    d.pc_range_xy = pc_range_xy;
    d.voxel_size = coder_voxel_size;
    d.out_size_factor = out_size_factor;
    d.max_num = max_num;
    d.score_threshold = (float)score_threshold;
    d.post_center_range = post_center_range;
    d.min_radius.assign(min_radius.begin(), min_radius.end());
    d.post_max_size = post_max_size;
    d.task_classes.clear();
    d.class_names.clear();
    for (const auto& t : tasks) {
        d.task_classes.push_back((int)t.size());
        for (const auto& n : t) d.class_names.push_back(n);
    }
    d.norm_bbox = true;
    return d;
}

}  // namespace p3d
