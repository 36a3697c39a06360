// BEVHeight network: config validation (bad keys/values -> InputError naming the key), presets,
// load-time checks (buffers vs config, shapes, unused tensors -> InputError naming the tensor),
// the per-frame path (no heap allocation after the first frame, bit-identical for 1/2/3
// threads), and the small helpers (channel softmax, SE gate) against naive formulas.
#include <catch.hpp>

#include <cmath>
#include <cstring>
#include <cstdlib>
#include <string>

#include "alloc_counter.h"
#include "engine/parallel.h"
#include "engine/kernels/channel_ops.h"
#include "pro3d/models/bev/height_net.h"
#include "pro3d/models/bev/model.h"
#include "weights_io/tensor_file.h"

using namespace p3d;
using json = nlohmann::json;

namespace {

std::string golden_path(const char* name) {
    const char* s = std::getenv("P3D_SOURCE_DIR");
    return std::string(s ? s : ".") + "/tests/golden/" + name;
}

std::string input_error(const json& j) {
    try {
        BevHeightConfig::from_json(j, "cfg.json");
    } catch (const InputError& e) {
        return e.what();
    }
    return "";
}

// The model config of the bundled bev_network_r50_b2 golden (its metadata config minus the
// camera keys, image size from in/img).
json golden_model_config(const TensorFile& f) {
    json j = json::parse(f.meta("config"));
    for (const char* k : {"cam_height", "cam_pitch_deg", "cam_yaw_deg", "focal", "orig_scale"}) j.erase(k);
    const TensorInfo* img = f.find("in/img");
    REQUIRE(img);
    j["final_h"] = img->shape[2];
    j["final_w"] = img->shape[3];
    return j;
}

std::string load_error(const TensorFile& f, const json& j) {
    try {
        WeightStore ws(f);
        BevHeightModel m;
        m.load(ws, BevHeightConfig::from_json(j, f.path()));
        ws.check_all_used();
    } catch (const InputError& e) {
        return e.what();
    }
    return "";
}

}  // namespace

TEST_CASE("bev config: presets and derived sizes", "[bev]") {
    BevHeightConfig a = BevHeightConfig::preset("r101_256x256");
    CHECK(a.img_depth == 101);
    CHECK(a.bev_x() == 256);
    CHECK(a.bev_y() == 256);
    CHECK(a.feat_h() == 54);
    CHECK(a.feat_w() == 96);
    CHECK(a.num_bins() == 90);
    CHECK(a.img_channels(0) == 256);
    CHECK(a.img_channels(3) == 2048);
    BevHeightConfig b = BevHeightConfig::from_json(json{{"preset", "r50_128x128"}}, "x");
    CHECK(b.img_depth == 50);
    CHECK(b.bev_x() == 128);
    CHECK(b.decode().voxel_size[0] == Approx(0.2));
    CHECK(b.decode().task_classes == std::vector<int>{1, 2, 2, 1, 2, 2});
    CHECK(b.decode().class_names.size() == 10);
    CHECK(b.grid().nx() == 128);
    // JSON round trip
    BevHeightConfig c = BevHeightConfig::from_json(b.to_json(), "rt");
    CHECK(c.to_json() == b.to_json());
}

TEST_CASE("bev config: malformed values name the key", "[bev][io]") {
    struct Bad {
        json j;
        const char* expect;
    };
    const Bad cases[] = {
        {json{{"bogus", 1}}, "config key 'bogus': unknown key"},
        {json{{"preset", "r34"}}, "config key 'preset': unknown preset"},
        {json{{"img_depth", 77}}, "config key 'img_depth'"},
        {json{{"img_depth", "101"}}, "config key 'img_depth': expected an integer"},
        {json{{"x_bound", {0, 1}}}, "config key 'x_bound': expected 3 numbers"},
        {json{{"x_bound", {10, 0, 0.4}}}, "config key 'x_bound'"},
        {json{{"d_bound", {-2, 0, 0}}}, "config key 'd_bound'"},
        {json{{"final_h", 100}}, "config key 'final_h'"},
        {json{{"height_mid", 30}}, "config key 'dcn_groups': must divide height_mid"},
        {json{{"min_radius", {1.0}}}, "config key 'min_radius'"},
        {json{{"tasks", json::array()}}, "config key 'tasks'"},
        {json{{"tasks", {{"car", 3}}}}, "config key 'tasks'"},
        {json{{"bev_neck_strides", {1, 2, 4}}}, "config key 'bev_neck_strides'"},
        {json{{"bev_neck_strides", {1, 2, 4, 16}}}, "config key 'bev_neck_strides': level 3 must be 8"},
        {json{{"img_neck_strides", {0.25, 0.5, 1, 4}}}, "config key 'img_neck_strides'"},
        {json{{"score_threshold", 1.5}}, "config key 'score_threshold'"},
        {json::array(), "config must be a JSON object"},
        // found by tests/fuzz (fuzz_config): a bound of more cells than an int holds was an
        // out-of-range float -> int conversion; an integer beyond int wrapped into the valid range
        {json{{"x_bound", {0, 1e300, 1e-300}}}, "config key 'x_bound': needs lo < hi, step > 0 and 1..4096 cells"},
        {json{{"y_bound", {-1e308, 1e308, 1}}}, "config key 'y_bound': needs lo < hi"},
        {json{{"final_h", 4294967552ll}}, "config key 'final_h': 4294967552 is out of range"},
        {json{{"bev_blocks", {2, 2}}, {"bev_strides", {1, 4294967298ll}}}, "config key 'bev_strides': 4294967298 is out of range"},
        {json{{"bev_blocks", std::vector<int>(17, 1)}, {"bev_strides", std::vector<int>(17, 2)}}, "config key 'bev_blocks': at most 16 stages"},
    };
    for (const Bad& b : cases) {
        const std::string err = input_error(b.j);
        INFO(b.j.dump() << " -> " << err);
        CHECK(err.find("cfg.json") == 0);
        CHECK(err.find(b.expect) != std::string::npos);
    }
    // non-finite numbers cannot come from JSON text, but NaN can from a parsed double
    json nan_cfg = {{"score_threshold", std::nan("")}};
    CHECK(!input_error(nan_cfg).empty());
}

TEST_CASE("bev model load: buffers, shapes and unused tensors are checked", "[bev][io]") {
    TensorFile f = TensorFile::open(golden_path("bev_network_r50_b2.safetensors"));
    const json ok = golden_model_config(f);
    CHECK(load_error(f, ok).empty());
    json j = ok;
    j["x_bound"] = {0.0, 51.2, 1.6};  // 32 cells: the file's voxel buffers say 16
    CHECK(load_error(f, j).find("backbone.voxel_size") != std::string::npos);
    j = ok;
    j["d_bound"] = {-2.5, 0.0, 12};  // same shapes, other bins
    CHECK(load_error(f, j).find("backbone.frustum") != std::string::npos);
    j = ok;
    j["z_bound"] = {-5.0, 3.0, 4.0};
    CHECK(load_error(f, j).find("backbone.voxel_size") != std::string::npos);
    j = ok;
    j["height_mid"] = 32;
    CHECK(load_error(f, j).find("shape") != std::string::npos);
    j = ok;
    j["tasks"] = {{"car"}};
    j["min_radius"] = {4};
    CHECK(load_error(f, j).find("not used by the model") != std::string::npos);
    j = ok;
    j["img_depth"] = 101;
    CHECK(load_error(f, j).find("missing") != std::string::npos);
}

TEST_CASE("bev model: no heap allocation after warm-up; 1/2/3 threads bit-identical", "[bev][alloc]") {
    TensorFile f = TensorFile::open(golden_path("bev_network_r50_b2.safetensors"));
    WeightStore ws(f);
    BevHeightModel model;
    model.load(ws, BevHeightConfig::from_json(golden_model_config(f), f.path()));
    const BevHeightConfig& cfg = model.config();
    Tensor img = f.read_f32(*f.find("in/img"));
    Tensor cam = f.read_f32(*f.find("in/cam_vec"));
    Tensor geom = f.read_f32(*f.find("in/geom_xyz"));
    const FrustumPlan plan =
        build_frustum_plan_from_points(geom.data(), cfg.num_bins(), cfg.feat_h(), cfg.feat_w(), cfg.grid());
    const int saved = num_threads();
    std::vector<std::vector<float>> heat;
    for (int t : {2, 1, 3}) {
        set_num_threads(t);
        Ctx ctx;
        BevHeadOutputs out;
        // Warm-up: frame 1 grows the arena and the output vector; frame 2 may still add free-list
        // entries to the arena (the first time frame-1 outputs are released). Then: nothing.
        model.forward(img, cam, plan, ctx, out);
        model.forward(img, cam, plan, ctx, out);
        long n = count_allocations([&] {
            model.forward(img, cam, plan, ctx, out);
            model.forward(img, cam, plan, ctx, out);
        });
        INFO("threads " << t);
        CHECK(n == 0);
        REQUIRE(out.num_tasks == 2);
        std::vector<float> v;
        for (const TaskHeadOutputs& o : out.tasks)
            for (const Tensor* x : {&o.reg, &o.height, &o.dim, &o.rot, &o.vel, &o.heatmap})
                v.insert(v.end(), x->data(), x->data() + x->numel());
        heat.push_back(v);
    }
    // With taps the backbone and neck run stage by stage the plain way (all of C2..C5 kept);
    // without, each neck level runs as soon as its stage exists: same numbers.
    {
        set_num_threads(2);
        Ctx ctx;
        BevHeadOutputs out;
        BevHeightTaps taps;
        model.forward(img, cam, plan, ctx, out, &taps);
        std::vector<float> v;
        for (const TaskHeadOutputs& o : out.tasks)
            for (const Tensor* x : {&o.reg, &o.height, &o.dim, &o.rot, &o.vel, &o.heatmap})
                v.insert(v.end(), x->data(), x->data() + x->numel());
        CHECK(v == heat[0]);
    }
    set_num_threads(saved);
    CHECK(heat[0] == heat[1]);
    CHECK(heat[0] == heat[2]);
}

TEST_CASE("bev helpers: channel softmax and SE gate vs naive", "[bev][kernel]") {
    const int64_t n = 2, c = 7, hw = 131;  // hw not a multiple of the 64-pixel chunk
    std::vector<float> x(n * c * hw), y = x;
    for (size_t i = 0; i < x.size(); ++i) x[i] = std::sin(0.37f * (float)i) * 6.f;
    y = x;
    softmax_channels_nchw_f32(y.data(), n, c, hw);
    for (int64_t b = 0; b < n; ++b)
        for (int64_t p = 0; p < hw; ++p) {
            double mx = -1e30, s = 0;
            for (int64_t k = 0; k < c; ++k) mx = std::max(mx, (double)x[(b * c + k) * hw + p]);
            for (int64_t k = 0; k < c; ++k) s += std::exp(x[(b * c + k) * hw + p] - mx);
            for (int64_t k = 0; k < c; ++k)
                REQUIRE(y[(b * c + k) * hw + p] == Approx(std::exp(x[(b * c + k) * hw + p] - mx) / s).epsilon(1e-5));
        }
    std::vector<float> g(n * c), z(x.size());
    for (size_t i = 0; i < g.size(); ++i) g[i] = 0.5f * (float)i - 3.f;
    se_gate_nchw_f32(x.data(), g.data(), n, c, hw, z.data());
    for (int64_t j = 0; j < n * c; ++j)
        for (int64_t p = 0; p < hw; p += 13)
            REQUIRE(z[j * hw + p] == Approx(x[j * hw + p] / (1.0 + std::exp(-g[j]))).epsilon(1e-6));
}

TEST_CASE("bev config + model: use_prior (BEVHeight w/ scene prior)", "[bev][io]") {
    // default false: a config without the key (every released / bundled file) is the 3-channel graph
    CHECK(!BevHeightConfig::preset("r101_256x256").use_prior);
    CHECK(BevHeightConfig::preset("r101_256x256").img_in_channels() == 3);
    BevHeightConfig p = BevHeightConfig::from_json(json{{"use_prior", true}}, "x");
    CHECK(p.use_prior);
    CHECK(p.img_in_channels() == 6);
    CHECK(BevHeightConfig::from_json(p.to_json(), "rt").use_prior);
    CHECK(p.to_json()["use_prior"] == true);
    CHECK(input_error(json{{"use_prior", 1}}).find("config key 'use_prior': must be true or false") != std::string::npos);
    CHECK(input_error(json{{"use_prior", "yes"}}).find("config key 'use_prior'") != std::string::npos);

    // the bundled prior golden: 6-channel stem; the same file as a 3-channel config is a shape error
    TensorFile f = TensorFile::open(golden_path("bev_network_prior_r18.safetensors"));
    json ok = golden_model_config(f);
    REQUIRE(ok["use_prior"] == true);
    CHECK(load_error(f, ok).empty());
    json j = ok;
    j["use_prior"] = false;
    CHECK(load_error(f, j).find("backbone.img_backbone.conv1.weight") != std::string::npos);
    WeightStore ws(f);
    BevHeightModel model;
    model.load(ws, BevHeightConfig::from_json(ok, f.path()));
    Tensor img = f.read_f32(*f.find("in/img"));
    Tensor prior = f.read_f32(*f.find("in/prior"));
    Ctx ctx;
    CHECK_THROWS_AS(model.image_input(img, nullptr, ctx), InputError);
    Tensor x = model.image_input(img, &prior, ctx);
    REQUIRE(x.shape() == Shape{1, 6, img.dim(2), img.dim(3)});
    CHECK(std::memcmp(x.data(), img.data(), sizeof(float) * img.numel()) == 0);
    CHECK(std::memcmp(x.data() + img.numel(), prior.data(), sizeof(float) * prior.numel()) == 0);
    // a 3-channel model refuses a prior
    TensorFile g = TensorFile::open(golden_path("bev_network_r50_b2.safetensors"));
    WeightStore gs(g);
    BevHeightModel plain;
    plain.load(gs, BevHeightConfig::from_json(golden_model_config(g), g.path()));
    Tensor gi = g.read_f32(*g.find("in/img"));
    CHECK_THROWS_AS(plain.image_input(gi, &gi, ctx), InputError);
    CHECK(plain.image_input(gi, nullptr, ctx).data() == gi.data());  // no copy without a prior
}
