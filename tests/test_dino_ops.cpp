// DINO kernels and config: top-k against its naive twin (ties, awkward sizes), the border-proposal
// rule against counts derived by hand (docs/dino.md; 1104 invalid tokens of 27552 at 864x1536),
// IEEE inf through the box refinement, post-processing, resize rule, config validation.
#include <catch.hpp>

#include <cmath>
#include <random>
#include <vector>

#include "engine/check.h"
#include "pro3d/models/dino/config.h"
#include "pro3d/models/dino/dino_ops.h"
#include "pro3d/models/dino/preprocess.h"
#include "pro3d/models/dino/vit.h"

using namespace p3d;
using namespace p3d::dino;

TEST_CASE("topk_desc_f32 equals its naive twin, ties to the lower index", "[kernel][dino]") {
    std::mt19937 rng(7);
    for (int64_t n : {1, 2, 7, 33, 100, 1001}) {
        for (int64_t k : {int64_t(1), std::min<int64_t>(n, 3), n / 2 + 1, n}) {
            std::vector<float> x((size_t)n);
            std::uniform_int_distribution<int> u(0, 9);  // many exact ties
            for (auto& v : x) v = (float)u(rng) * 0.5f;
            if (n > 3) x[2] = INFINITY, x[3] = -INFINITY;
            std::vector<int32_t> a((size_t)k), e((size_t)k), scratch((size_t)n);
            topk_desc_f32(n, x.data(), k, a.data(), scratch.data());
            topk_desc_f32_ref(n, x.data(), k, e.data());
            INFO("n " << n << " k " << k);
            CHECK(a == e);
            for (int64_t i = 1; i < k; ++i) {
                CHECK(x[(size_t)a[(size_t)i - 1]] >= x[(size_t)a[(size_t)i]]);
                if (x[(size_t)a[(size_t)i - 1]] == x[(size_t)a[(size_t)i]]) CHECK(a[(size_t)i - 1] < a[(size_t)i]);
            }
        }
    }
}

TEST_CASE("proposals: invalid border tokens at 864x1536 match the spec's count", "[kernel][dino]") {
    const int64_t h[4] = {108, 54, 27, 14}, w[4] = {192, 96, 48, 24};
    const int64_t N = 20736 + 5184 + 1296 + 336;
    std::vector<float> logit((size_t)N * 4);
    std::vector<uint8_t> valid((size_t)N);
    proposals_f32(4, h, w, logit.data(), valid.data());
    int64_t invalid = 0, invalid_l[4] = {0, 0, 0, 0}, t = 0;
    for (int l = 0; l < 4; ++l)
        for (int64_t i = 0; i < h[l] * w[l]; ++i, ++t)
            if (!valid[(size_t)t]) ++invalid, ++invalid_l[l];
    CHECK(invalid == 1104);  // docs/dino.md, "Tests and bench"
    // level 0: 2 border columns each side and 1 border row each side; level 1: 1-pixel border
    CHECK(invalid_l[0] == 108 * 192 - (108 - 2) * (192 - 4));
    CHECK(invalid_l[1] == 54 * 96 - 52 * 94);
    CHECK(invalid_l[2] == 0);
    CHECK(invalid_l[3] == 0);
    // invalid -> +inf on all four; valid -> exact logit of ((j + .5) / W, (i + .5) / H, .05 * 2^l, ...)
    CHECK((std::isinf(logit[0]) && logit[0] > 0));
    CHECK(std::isinf(logit[3]));
    const int64_t tok = 5 * 192 + 7;  // level 0, row 5, column 7
    REQUIRE(valid[(size_t)tok]);
    const double px = 7.5 / 192, py = 5.5 / 108;
    CHECK(logit[(size_t)tok * 4] == Approx(std::log(px / (1 - px))).epsilon(1e-6));
    CHECK(logit[(size_t)tok * 4 + 1] == Approx(std::log(py / (1 - py))).epsilon(1e-6));
    CHECK(logit[(size_t)tok * 4 + 2] == Approx(std::log(0.05 / 0.95)).epsilon(1e-6));
    const int64_t tok3 = 20736 + 5184 + 1296 + 3;  // level 3: w = h = 0.4
    CHECK(logit[(size_t)tok3 * 4 + 3] == Approx(std::log(0.4 / 0.6)).epsilon(1e-6));
}

TEST_CASE("box refinement keeps IEEE inf semantics (sigmoid(+inf) = 1, no NaN)", "[kernel][dino]") {
    CHECK(sigmoid_f32(INFINITY) == 1.f);
    CHECK(sigmoid_f32(-INFINITY) == 0.f);
    CHECK(inverse_sigmoid_f32(1.f, 1e-3f) == Approx(std::log(1.0 / 1e-3)).epsilon(1e-6));
    CHECK(inverse_sigmoid_f32(0.f, 1e-3f) == Approx(std::log(1e-3)).epsilon(1e-6));
    CHECK(inverse_sigmoid_f32(2.f, 1e-3f) == inverse_sigmoid_f32(1.f, 1e-3f));  // clamped
    // a border proposal: ref = sigmoid(+inf) = 1 on all four; refinement stays finite
    const float ref[4] = {sigmoid_f32(INFINITY), 1.f, 1.f, 1.f};
    const float delta[4] = {-7.f, 0.f, 0.5f, -100.f};
    float out[4];
    box_refine_f32(1, delta, ref, 1e-3f, out);
    for (int c = 0; c < 4; ++c) CHECK(std::isfinite(out[c]));
    CHECK(out[0] == Approx(1.0 / (1.0 + std::exp(-(-7.0 + std::log(1e3))))).epsilon(1e-5));
    CHECK(out[3] < 1e-20f);
}

TEST_CASE("post_process: top-k over queries x classes, cxcywh -> xyxy in pixels", "[kernel][dino]") {
    // 3 queries x 2 classes
    const float logits[6] = {0.f, 2.f, -1.f, 3.f, 1.f, -5.f};
    const float boxes[12] = {0.5f, 0.5f, 0.2f, 0.4f, 0.1f, 0.2f, 0.1f, 0.1f, 0.9f, 0.9f, 0.2f, 0.2f};
    float dets[4 * 6], prob[6];
    int32_t idx[6], top[4];
    post_process_f32(3, 2, logits, boxes, 4, 100.f, 200.f, dets, prob, idx, top);
    // order: q1c1 (3), q0c1 (2), q2c0 (1), q0c0 (0)
    const float want_q[4] = {1, 0, 2, 0}, want_c[4] = {1, 1, 0, 0}, want_logit[4] = {3, 2, 1, 0};
    for (int r = 0; r < 4; ++r) {
        const float* b = boxes + (int)want_q[r] * 4;
        CHECK(dets[r * 6 + 5] == want_c[r]);
        CHECK(dets[r * 6 + 4] == Approx(1.0 / (1.0 + std::exp(-want_logit[r]))));
        CHECK(dets[r * 6 + 0] == Approx((b[0] - b[2] / 2) * 200));
        CHECK(dets[r * 6 + 1] == Approx((b[1] - b[3] / 2) * 100));
        CHECK(dets[r * 6 + 2] == Approx((b[0] + b[2] / 2) * 200));
        CHECK(dets[r * 6 + 3] == Approx((b[1] + b[3] / 2) * 100));
    }
}

TEST_CASE("transpose_f32 on awkward shapes", "[kernel][dino]") {
    for (auto [r, c] : std::vector<std::pair<int64_t, int64_t>>{{1, 1}, {1, 37}, {33, 1}, {65, 97}, {256, 31}}) {
        std::vector<float> s((size_t)(r * c)), d((size_t)(r * c));
        for (size_t i = 0; i < s.size(); ++i) s[i] = (float)i;
        transpose_f32(r, c, s.data(), d.data());
        bool ok = true;
        for (int64_t i = 0; i < r; ++i)
            for (int64_t j = 0; j < c; ++j) ok = ok && d[(size_t)(j * r + i)] == s[(size_t)(i * c + j)];
        CHECK(ok);
    }
}

TEST_CASE("dino_resize_hw follows DINO's get_size_with_aspect_ratio", "[dino]") {
    int oh, ow;
    dino_resize_hw(1080, 1920, 864, 1536, oh, ow);
    CHECK((oh == 864 && ow == 1536));
    dino_resize_hw(480, 640, 800, 1333, oh, ow);  // 800 x 1066
    CHECK((oh == 800 && ow == 1066));
    dino_resize_hw(500, 2000, 800, 1333, oh, ow);  // capped: size = round(1333 * 500 / 2000) = 333
    CHECK((oh == 333 && ow == 1332));
    dino_resize_hw(800, 600, 800, 1333, oh, ow);  // shorter side is w
    CHECK((oh == 1066 && ow == 800));
    dino_resize_hw(800, 1200, 800, 0, oh, ow);  // already the size, no cap
    CHECK((oh == 800 && ow == 1200));
}

static nlohmann::json good_cfg() {
    return nlohmann::json::parse(R"({"num_classes": 7, "d_model": 32, "nheads": 4, "num_levels": 4, "enc_points": 2,
      "dec_points": 3, "enc_layers": 2, "dec_layers": 3, "dim_feedforward": 48, "num_queries": 40, "num_select": 30,
      "backbone_depth": 50, "backbone_width": 4, "return_interm_indices": [1, 2, 3], "gn_groups": 8,
      "pe_temperature": 20.0, "dn_labelbook_size": 7, "resize_short": 64, "resize_max": 420,
      "mean": [0.485, 0.456, 0.406], "std": [0.229, 0.224, 0.225]})");
}

TEST_CASE("DinoConfig validates every key", "[dino][io]") {
    DinoConfig c = DinoConfig::from_json(good_cfg(), "w.safetensors");
    CHECK(c.num_queries == 40);
    CHECK(c.class_name(3) == "3");
    auto expect = [](nlohmann::json j, const std::string& msg) {
        try {
            DinoConfig::from_json(j, "w.safetensors");
            FAIL("accepted a bad config, expected: " << msg);
        } catch (const InputError& e) {
            INFO(e.what());
            CHECK(std::string(e.what()).find("w.safetensors: DINO config") == 0);
            CHECK(std::string(e.what()).find(msg) != std::string::npos);
        }
    };
    auto with = [](const char* k, nlohmann::json v) {
        nlohmann::json j = good_cfg();
        j[k] = v;
        return j;
    };
    nlohmann::json j = good_cfg();
    j.erase("d_model");
    expect(j, "missing key 'd_model'");
    expect(with("d_model", 30), "not divisible by nheads");
    expect(with("gn_groups", 5), "not divisible by gn_groups");
    expect(with("nheads", "4"), "'nheads' must be an integer");
    expect(with("num_levels", 2), "num_levels 2 < number of backbone stages 3");
    expect(with("num_levels", 9), "'num_levels' = 9 is outside");
    expect(with("backbone_depth", 42), "backbone_depth 42");
    expect(with("return_interm_indices", nlohmann::json::array({2, 1})), "strictly increasing");
    expect(with("return_interm_indices", nlohmann::json::array({1, 4})), "entries must be integers in [0, 3]");
    expect(with("std", nlohmann::json::array({0.2, 0.0, 0.2})), "'std'[1]");
    expect(with("mean", nlohmann::json::array({0.2, 0.2})), "'mean' must be a list of 3 numbers");
    expect(with("pe_temperature", -1.0), "'pe_temperature' must be > 0");
    expect(with("num_select", 281), "num_select 281 > num_queries * num_classes");
    expect(with("class_names", nlohmann::json::array({"a", "b"})), "'class_names' must be a list of num_classes = 7");
    expect(nlohmann::json::array(), "must be a JSON object");
    expect(with("resize", "bicubic"), "'resize' must be");
    expect(with("resize", 1), "'resize' must be");
    CHECK(c.resize == "pil_bilinear");  // optional key, default = DINO's own (PIL) resize
    CHECK(DinoConfig::from_json(with("resize", "cv_linear"), "x").resize == "cv_linear");
    nlohmann::json names = with("class_names", nlohmann::json::array({"a", "b", "c", "d", "e", "f", "g"}));
    CHECK(DinoConfig::from_json(names, "x").class_name(6) == "g");
}

static nlohmann::json good_vit_cfg() {
    nlohmann::json j = good_cfg();
    j.erase("backbone_depth");
    j.erase("backbone_width");
    j.erase("return_interm_indices");
    j.update(nlohmann::json::parse(R"({"backbone": "vit", "vit_patch": 16, "vit_dim": 64, "vit_depth": 2,
      "vit_heads": 2, "vit_mlp_dim": 128, "vit_pretrain_grid": 4, "vit_use_cls_token": false,
      "vit_final_norm": false, "vit_scale_factors": [2.0, 1.0, 0.5], "vit_top_block": "maxpool",
      "vit_sfp_channels": 32})"));
    return j;
}

TEST_CASE("DinoConfig: the ViT backbone keys", "[dino][io]") {
    DinoConfig c = DinoConfig::from_json(good_vit_cfg(), "w.safetensors");
    CHECK(c.is_vit());
    CHECK(c.backbone_levels() == 4);
    CHECK(DinoConfig::from_json(good_cfg(), "w.safetensors").backbone == "resnet");  // optional key
    auto expect = [](nlohmann::json j, const std::string& msg) {
        try {
            DinoConfig::from_json(j, "w.safetensors");
            FAIL("accepted a bad config, expected: " << msg);
        } catch (const InputError& e) {
            INFO(e.what());
            CHECK(std::string(e.what()).find("w.safetensors: DINO config") == 0);
            CHECK(std::string(e.what()).find(msg) != std::string::npos);
        }
    };
    auto with = [](const char* k, nlohmann::json v) {
        nlohmann::json j = good_vit_cfg();
        j[k] = v;
        return j;
    };
    nlohmann::json j = good_vit_cfg();
    j.erase("vit_dim");
    expect(j, "missing key 'vit_dim'");
    expect(with("backbone", "swin"), "'backbone' must be");
    expect(with("vit_heads", 3), "vit_dim 64 is not divisible by vit_heads 3");
    expect(with("vit_patch", 12), "must be a power of two");
    expect(with("vit_scale_factors", nlohmann::json::array({1.0, 2.0})), "strictly decreasing");
    expect(with("vit_scale_factors", nlohmann::json::array({3.0})), "entries must be 4, 2, 1 or 0.5");
    expect(with("vit_scale_factors", nlohmann::json::array()), "list of 1..4 numbers");
    expect(with("vit_top_block", "p6"), "'vit_top_block' must be");
    expect(with("vit_use_cls_token", 1), "'vit_use_cls_token' must be true or false");
    expect(with("num_levels", 3), "num_levels 3 < number of backbone pyramid levels 4");
    nlohmann::json x4 = with("vit_scale_factors", nlohmann::json::array({4.0, 1.0}));
    x4["vit_dim"] = 66;
    x4["vit_heads"] = 1;
    expect(x4, "divisible by 4 for scale factor 4");
}

TEST_CASE("pos_bicubic_f32 equals its naive twin (up, down, non-square, 1x1)", "[kernel][dino]") {
    std::mt19937 rng(3);
    std::normal_distribution<float> nd(0.f, 1.f);
    for (int64_t G : {1, 3, 14}) {
        const int64_t D = 5;
        std::vector<float> t((size_t)(G * G * D));
        for (auto& v : t) v = nd(rng);
        for (auto hw : {std::pair<int64_t, int64_t>{1, 1}, {2, 7}, {54, 96}, {G, G + 1}, {13, 3}}) {
            const int64_t n = hw.first * hw.second * D;
            std::vector<float> a((size_t)n), b((size_t)n);
            pos_bicubic_f32(G, D, t.data(), hw.first, hw.second, a.data());
            pos_bicubic_f32_ref(G, D, t.data(), hw.first, hw.second, b.data());
            double worst = 0;
            for (int64_t i = 0; i < n; ++i) worst = std::max(worst, (double)std::fabs(a[(size_t)i] - b[(size_t)i]));
            INFO("G " << G << " out " << hw.first << "x" << hw.second);
            CHECK(worst < 1e-5);
        }
    }
    // same grid: the cubic weights at fraction 0 are (0, 1, 0, 0): the table itself
    std::vector<float> t(3 * 3 * 2), o(t.size());
    for (size_t i = 0; i < t.size(); ++i) t[i] = (float)i;
    pos_bicubic_f32_ref(3, 2, t.data(), 3, 3, o.data());
    for (size_t i = 0; i < t.size(); ++i) CHECK(o[i] == Approx(t[i]).margin(1e-12));
}
