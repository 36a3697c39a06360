// Pro3D model-level properties: no heap allocation after the first frame (joint and per_prompt, fixed K),
// bit-identical outputs for 1/2/3 threads (both modes), per_prompt with one prompt = joint with
// that prompt, the prior rule, config validation, and the 2D <-> 3D link on hand-made boxes.
#include <catch.hpp>

#include <cmath>
#include <cstring>

#include "alloc_counter.h"
#include "engine/parallel.h"
#include "pro3d/models/bev/voxel_pool.h"
#include "pro3d/models/pro3d/link.h"
#include "pro3d/models/pro3d/model.h"
#include "weights_io/tensor_file.h"

using namespace p3d;

namespace {

// A model and inputs from a bundled pro3d golden (as pro3d/tools/golden/golden_pro3d.cpp builds them).
struct Fixture {
    TensorFile file;
    Pro3DModel model;
    Tensor img, prior, cam;
    FrustumPlan plan;
    std::vector<float> boxes;
    std::vector<int> classes;

    explicit Fixture(const std::string& path) : file(TensorFile::open(path)) {
        WeightStore ws(file);
        nlohmann::json mj = nlohmann::json::parse(file.meta("config"));
        for (const char* k : {"cam_height", "cam_pitch_deg", "cam_yaw_deg", "focal", "orig_scale", "num_prompts"})
            mj.erase(k);
        Tensor frame = file.read_f32(*file.find("in/img"));
        mj["final_h"] = frame.dim(2);
        mj["final_w"] = frame.dim(3);
        // the golden also holds in/ and out/ tensors, so check_all_used is not called here
        model.load(ws, Pro3DConfig::from_json(mj, path));
        img = frame;
        if (file.find("in/prior")) prior = file.read_f32(*file.find("in/prior"));
        cam = file.read_f32(*file.find("in/cam_vec"));
        const BevHeightConfig& b = model.config().bev;
        Tensor geom = file.read_f32(*file.find("in/geom_xyz"));
        plan = build_frustum_plan_from_points(geom.data(), b.num_bins(), b.feat_h(), b.feat_w(), b.grid());
        Tensor pb = file.read_f32(*file.find("in/prompt_boxes"));
        Tensor pc = file.read_f32(*file.find("in/prompt_classes"));
        boxes.assign(pb.data(), pb.data() + pb.numel());
        for (int64_t i = 0; i < pc.numel(); ++i) classes.push_back((int)pc.data()[i]);
    }
    int K() const { return (int)classes.size(); }
    Tensor input(Ctx& ctx) const { return model.image_input(img, prior.defined() ? &prior : nullptr, ctx); }
};

std::vector<float> flat(const BevHeadOutputs& h) {
    std::vector<float> v;
    for (const TaskHeadOutputs& t : h.tasks)
        for (const Tensor* x : {&t.reg, &t.height, &t.dim, &t.rot, &t.vel, &t.heatmap})
            v.insert(v.end(), x->data(), x->data() + x->numel());
    return v;
}

}  // namespace

TEST_CASE("pro3d joint: no heap allocation after the first frame", "[pro3d][alloc]") {
    Fixture f("tests/golden/pro3d_joint.safetensors");
    REQUIRE(f.K() == 5);
    Ctx ctx;
    set_num_threads(2);
    BevHeadOutputs out;
    float checksum = 0;
    auto frame = [&] {
        Tensor x = f.input(ctx);
        f.model.forward(x, f.cam, f.plan, f.boxes.data(), f.classes.data(), f.K(), ctx, out);
        checksum += out.tasks[0].heatmap.data()[0];
    };
    frame();
    const long n = count_allocations([&] {
        frame();
        frame();
    });
    CHECK(n == 0);
    CHECK(out.num_tasks == 3);
    CHECK(std::isfinite(checksum));
    static int* volatile sink;  // the counter counts
    CHECK(count_allocations([] {
              sink = new int(3);
              delete sink;
          }) >= 1);
}

TEST_CASE("pro3d per_prompt: no heap allocation after the first frame", "[pro3d][alloc]") {
    Fixture f("tests/golden/pro3d_per_prompt.safetensors");
    REQUIRE(f.model.config().fusion_mode == FusionMode::per_prompt);
    REQUIRE(f.K() == 2);
    Ctx ctx;
    BoxDecoder dec(f.model.config().bev.decode());
    std::vector<Pro3DPromptBox> kept;
    Pro3DPass work;  // the passes' heads and boxes, reused as Pro3DDetector does
    for (int t : {1, 2}) {
        set_num_threads(t);
        float checksum = 0;
        auto frame = [&] {
            Tensor x = f.input(ctx);
            f.model.forward_per_prompt(x, f.cam, f.plan, f.boxes.data(), f.classes.data(), f.K(), ctx, dec, kept,
                                       nullptr, false, nullptr, &work);
            for (const Pro3DPromptBox& k : kept) checksum += k.box.score;
        };
        frame();
        const long n = count_allocations([&] {
            frame();
            frame();
        });
        INFO(t << " threads");
        CHECK(n == 0);
        CHECK(!kept.empty());
        CHECK(std::isfinite(checksum));
    }
    set_num_threads(2);
}

TEST_CASE("pro3d: bit-identical head outputs for 1, 2 and 3 threads", "[pro3d][threads]") {
    for (const char* path : {"tests/golden/pro3d_joint.safetensors", "tests/golden/pro3d_per_prompt.safetensors",
                             "tests/golden/pro3d_noprior_fpn_appearance.safetensors"}) {
        Fixture f(path);
        Ctx ctx;
        BoxDecoder dec(f.model.config().bev.decode());
        std::vector<float> ref;
        for (int t : {1, 2, 3}) {
            set_num_threads(t);
            Tensor x = f.input(ctx);
            std::vector<float> v;
            if (f.model.config().fusion_mode == FusionMode::joint) {
                BevHeadOutputs out;
                f.model.forward(x, f.cam, f.plan, f.boxes.data(), f.classes.data(), f.K(), ctx, out);
                v = flat(out);
            } else {
                std::vector<Pro3DPromptBox> kept;
                std::vector<Pro3DPass> passes;
                f.model.forward_per_prompt(x, f.cam, f.plan, f.boxes.data(), f.classes.data(), f.K(), ctx, dec, kept,
                                           &passes);
                for (const Pro3DPass& p : passes) {
                    std::vector<float> h = flat(p.heads);
                    v.insert(v.end(), h.begin(), h.end());
                }
                for (const Pro3DPromptBox& k : kept) v.push_back(k.box.score);
            }
            INFO(path << " threads " << t);
            REQUIRE(!v.empty());
            if (ref.empty())
                ref = v;
            else
                CHECK((v.size() == ref.size() && std::memcmp(ref.data(), v.data(), v.size() * 4) == 0));
        }
    }
    set_num_threads(2);
}

TEST_CASE("pro3d: a per_prompt pass with one prompt equals joint mode with that prompt", "[pro3d]") {
    Fixture f("tests/golden/pro3d_per_prompt.safetensors");
    Ctx ctx;
    BoxDecoder dec(f.model.config().bev.decode());
    Tensor x = f.input(ctx);
    std::vector<Pro3DPromptBox> kept;
    std::vector<Pro3DPass> passes;
    f.model.forward_per_prompt(x, f.cam, f.plan, f.boxes.data(), f.classes.data(), f.K(), ctx, dec, kept, &passes);
    REQUIRE(passes.size() == 2);
    BevHeadOutputs joint;
    f.model.forward(x, f.cam, f.plan, f.boxes.data() + 4, f.classes.data() + 1, 1, ctx, joint);
    const std::vector<float> a = flat(passes[1].heads), b = flat(joint);
    REQUIRE(a.size() == b.size());
    CHECK(std::memcmp(a.data(), b.data(), a.size() * 4) == 0);
    // and K = 0 runs nothing
    f.model.forward(x, f.cam, f.plan, nullptr, nullptr, 0, ctx, joint);
    CHECK(joint.num_tasks == 0);
    CHECK(joint.tasks.empty());
}

TEST_CASE("pro3d: the prior rule", "[pro3d]") {
    Fixture with("tests/golden/pro3d_joint.safetensors");
    Fixture without("tests/golden/pro3d_noprior_fpn_appearance.safetensors");
    Ctx ctx;
    REQUIRE(with.model.config().use_prior);
    CHECK_THROWS_AS(with.model.image_input(with.img, nullptr, ctx), InputError);
    Tensor x = with.model.image_input(with.img, &with.prior, ctx);
    CHECK(x.shape() == Shape{1, 6, 64, 128});
    CHECK(x.data()[x.numel() - 1] == with.prior.data()[with.prior.numel() - 1]);
    CHECK(x.data()[0] == with.img.data()[0]);
    REQUIRE(!without.model.config().use_prior);
    CHECK_THROWS_AS(without.model.image_input(without.img, &without.img, ctx), InputError);
    std::vector<int> bad = {9, 0, 0, 0, 0};
    BevHeadOutputs out;
    CHECK_THROWS_AS(with.model.forward(x, with.cam, with.plan, with.boxes.data(), bad.data(), 5, ctx, out), InputError);
}

TEST_CASE("pro3d config: every bad value names its key; to_json round-trips", "[pro3d][config]") {
    auto fails_on = [](const nlohmann::json& j, const std::string& key) {
        try {
            Pro3DConfig::from_json(j, "cfg.json");
        } catch (const InputError& e) {
            const std::string m = e.what();
            INFO(m);
            return m.find("cfg.json") != std::string::npos && m.find("'" + key + "'") != std::string::npos;
        }
        return false;
    };
    CHECK(fails_on({{"fusion_mode", "both"}}, "fusion_mode"));
    CHECK(fails_on({{"prompt_pe", 3}}, "prompt_pe"));
    CHECK(fails_on({{"class_token", "name"}}, "class_token"));
    CHECK(fails_on({{"bev_encoder", "resnet"}}, "bev_encoder"));
    CHECK(fails_on({{"use_prior", 1}}, "use_prior"));
    CHECK(fails_on({{"prompt_half_pixel", "yes"}}, "prompt_half_pixel"));
    CHECK(fails_on({{"fusion_heads", 7}}, "fusion_heads"));
    CHECK(fails_on({{"fusion_mlp", 0}}, "fusion_mlp"));
    CHECK(fails_on({{"fusion_downsample", -2}}, "fusion_downsample"));
    CHECK(fails_on({{"fusion_heads", 4294967298ll}}, "fusion_heads"));  // wrapped to 2 before the range check
    CHECK(fails_on({{"fusion_mlp", 18446744073709551615ull}}, "fusion_mlp"));
    CHECK(fails_on({{"bev_conv_out", 1.5}}, "bev_conv_out"));
    CHECK(fails_on({{"link_iou", 1.5}}, "link_iou"));
    CHECK(fails_on({{"prompt_classes", {"car", "car"}}}, "prompt_classes"));
    CHECK(fails_on({{"class_groups", {{"vehicle", {"car"}}}}}, "class_groups"));  // other classes in no group
    CHECK(fails_on({{"class_groups", {{"truck", {"car"}}}}}, "class_groups"));    // not a head class
    CHECK(fails_on({{"preset", "pro3d_huge"}}, "preset"));
    CHECK(fails_on({{"bogus", 1}}, "bogus"));
    CHECK(fails_on({{"img_depth", 19}}, "img_depth"));  // a BEVHeight key, validated by BevHeightConfig
    CHECK(fails_on({{"tasks", {{"vehicle"}, {"cyclist"}}}}, "min_radius"));

    const Pro3DConfig r101 = Pro3DConfig::from_json(nlohmann::json::object(), "x");
    CHECK(r101.d() == 512);
    CHECK(r101.img_in_channels() == 6);
    CHECK(r101.bev.img_depth == 101);
    CHECK(r101.bev.final_h == 864);
    CHECK(r101.group_labels() == std::vector<int>{0, 0, 0, 0, 2, 1, 1, 1, 1});
    Pro3DConfig c = Pro3DConfig::from_json({{"preset", "pro3d_tiny"}, {"fusion_mode", "per_prompt"},
                                            {"prompt_pe", "linear"}, {"use_prior", false}},
                                           "x");
    CHECK(c.d() == 64);
    CHECK(c.fusion_mode == FusionMode::per_prompt);
    CHECK(Pro3DConfig::from_json(c.to_json(), "x").to_json() == c.to_json());
}

// Camera at the ego origin looking along +x: camera (x right, y down, z forward) = (-y, -z, x);
// f = 100, principal point (200, 100), image 400 x 200. A unit cube centred at (10, 0, 0) spans
// x 9.5..10.5, y and z -0.5..0.5: its nearest face projects to 200 +- 50 / 9.5, 100 +- 50 / 9.5.
TEST_CASE("pro3d link: projection, IoU, greedy assignment and per_prompt rule", "[pro3d][link]") {
    const Mat3 K = {100, 0, 200, 0, 100, 100, 0, 0, 1};
    const Mat4 T = {0, -1, 0, 0, 0, 0, -1, 0, 1, 0, 0, 0, 0, 0, 0, 1};
    const double e = 50.0 / 9.5;
    auto cube = [](float y, float score, int label) {
        Box3D b;
        b.x = 10, b.y = y, b.z = -0.5f, b.dx = 1, b.dy = 1, b.dz = 1, b.yaw = 0, b.score = score, b.label = label;
        return b;
    };
    // box 0: lower score; box 1: higher score, same place; box 2: far right (clipped at u = 400)
    std::vector<Box3D> boxes = {cube(0, 0.5f, 0), cube(0, 0.9f, 0), cube(-20, 0.7f, 2)};
    const float exact[4] = {(float)(200 - e), (float)(100 - e), (float)(200 + e), (float)(100 + e)};
    // prompt 0: half overlap (shifted by half a width: IoU 1/3); prompt 1: exact; prompt 2: exact but
    // of another group; prompt 3: nowhere near any box
    const float pb[16] = {200, exact[1], (float)(200 + 2 * e), exact[3], exact[0], exact[1], exact[2], exact[3],
                          exact[0], exact[1], exact[2], exact[3], 0, 0, 10, 10};
    const int grp[4] = {0, 0, 1, 2};
    PromptLink L;
    link_prompts(boxes, pb, grp, 4, K, T, 400, 200, 0.3, nullptr, L);
    REQUIRE(L.proj.size() == 3);
    for (int j = 0; j < 4; ++j) CHECK(L.proj[0][j] == Approx(exact[j]).epsilon(1e-6));
    CHECK(L.proj[2][0] == Approx(200 + 100 * 19.5 / 10.5));
    CHECK(L.proj[2][2] == 400.0);  // 200 + 100 * 20.5 / 9.5 = 415.8, clipped
    CHECK(L.proj[2][1] == Approx(100 - e));
    CHECK(L.iou[0 * 4 + 0] == Approx(1.0 / 3).epsilon(1e-5));
    CHECK(L.iou[0 * 4 + 1] == Approx(1.0).epsilon(1e-5));
    CHECK(L.iou[1 * 4 + 2] == Approx(1.0).epsilon(1e-5));
    CHECK(L.iou[2 * 4 + 1] == 0.0);
    // box 1 (score 0.9) goes first and takes prompt 1; box 0 gets prompt 0 (1/3 >= 0.3)
    CHECK(L.assign == std::vector<int>{0, 1, -1});
    CHECK(L.iou_2d[0] == Approx(1.0 / 3).epsilon(1e-5));
    CHECK(L.iou_2d[1] == Approx(1.0).epsilon(1e-5));
    CHECK(L.iou_2d[2] == 0.0);  // label 2: only prompt 3 is of its group, IoU 0
    CHECK(L.unlifted == std::vector<uint8_t>{0, 0, 1, 1});
    // threshold 0.4: box 0 is unsupported and reports its best IoU of the group (prompt 1, taken)
    link_prompts(boxes, pb, grp, 4, K, T, 400, 200, 0.4, nullptr, L);
    CHECK(L.assign == std::vector<int>{-1, 1, -1});
    CHECK(L.iou_2d[0] == Approx(1.0).epsilon(1e-5));
    CHECK(L.unlifted == std::vector<uint8_t>{1, 0, 1, 1});
    // per_prompt: box i is prompt own[i]'s; below the threshold it is unsupported but lifted
    const int own[3] = {0, 1, 3};
    link_prompts(boxes, pb, grp, 4, K, T, 400, 200, 0.4, own, L);
    CHECK(L.assign == std::vector<int>{-1, 1, -1});
    CHECK(L.iou_2d[0] == Approx(1.0 / 3).epsilon(1e-5));
    CHECK(L.unlifted == std::vector<uint8_t>{0, 0, 1, 0});
}
