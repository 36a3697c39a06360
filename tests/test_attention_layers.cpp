// Attention-area layers: every bundled golden passes, the per-frame path makes no heap allocation
// after the first frame, results do not depend on the thread count, masks behave as documented
// and broken layer contracts throw.
#include <catch.hpp>

#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>

#include <nlohmann/json.hpp>

#include "alloc_counter.h"
#include "engine/parallel.h"
#include "layers/activations.h"
#include "layers/attention.h"
#include "layers/deform_attn.h"
#include "layers/norm.h"
#include "layers/pos_embed.h"
#include "pro3d/tools/golden/golden.h"
#include "weights_io/weight_store.h"

using namespace p3d;

namespace {

std::string golden_path(const std::string& f) { return "tests/golden/" + f; }

bool bits_equal(const Tensor& a, const Tensor& b) {
    return a.shape() == b.shape() && std::memcmp(a.data(), b.data(), a.numel() * sizeof(float)) == 0;
}

// The inputs of a golden file, as float tensors (bool/int converted like run_golden does).
Tensor golden_input(const TensorFile& f, const std::string& name) {
    const TensorInfo* t = f.find("in/" + name);
    REQUIRE(t != nullptr);
    if (t->dtype == DType::I64 || t->dtype == DType::I32) {
        auto v = f.read_i64(*t);
        Tensor x = Tensor::empty(t->to_shape());
        for (size_t i = 0; i < v.size(); ++i) x.data()[i] = (float)v[i];
        return x;
    }
    return f.read_f32(*t);
}

}  // namespace

TEST_CASE("every bundled attention golden passes", "[golden][attention]") {
    std::ifstream in("tests/golden/manifest.json");
    REQUIRE(in.good());
    nlohmann::json m = nlohmann::json::parse(in);
    int n = 0;
    for (const auto& e : m["goldens"]) {
        const std::string file = e["file"];
        if (file.rfind("attention_", 0) != 0) continue;
        GoldenReport r = run_golden(golden_path(file));
        INFO(file << ": " << r.error);
        for (const auto& o : r.outputs) INFO(o.name << " max_abs " << o.max_abs << " " << o.detail);
        CHECK(r.pass);
        ++n;
    }
    CHECK(n >= 20);
}

TEST_CASE("MSDeformAttn: no allocation after the first frame, same bits for 1 and 2 threads", "[layer][attention]") {
    TensorFile f = TensorFile::open(golden_path("attention_msda_points_pad.safetensors"));
    WeightStore ws(f);
    const Tensor ss = golden_input(f, "spatial_shapes");
    int64_t hw[8];
    for (int i = 0; i < 8; ++i) hw[i] = (int64_t)ss.data()[i];
    MsdaLevels lv = MsdaLevels::from_hw(hw, 4);
    MSDeformAttn at;
    at.load(ws, "attn", 64, 2, 4, 3);
    ws.check_all_used();
    Tensor q = golden_input(f, "query"), ref = golden_input(f, "ref"), x = golden_input(f, "input"),
           pm = golden_input(f, "padding_mask");
    Ctx ctx;
    const int before = num_threads();
    set_num_threads(1);
    Tensor y1 = at.forward(q, ref, x, lv, &pm, ctx).clone();
    set_num_threads(2);
    Tensor y2 = at.forward(q, ref, x, lv, &pm, ctx).clone();
    CHECK(bits_equal(y1, y2));
    long allocs = count_allocations([&] {
        for (int frame = 0; frame < 3; ++frame) {
            Tensor y = at.forward(q, ref, x, lv, &pm, ctx);
            (void)y;
        }
    });
    set_num_threads(before);
    CHECK(allocs == 0);
}

TEST_CASE("MultiheadAttention / norms / encodings: no allocation after the first frame", "[layer][attention]") {
    TensorFile f = TensorFile::open(golden_path("attention_mha_seqfirst_masks.safetensors"));
    WeightStore ws(f);
    MultiheadAttention mha;
    mha.load(ws, "attn", 32, 4);
    Tensor q = golden_input(f, "query"), k = golden_input(f, "key"), v = golden_input(f, "value");
    Tensor kpm = golden_input(f, "key_padding_mask");
    LayerNorm ln;
    ln.d = 32;  // no affine
    Ctx ctx;
    SinePosEmbed pe = SinePosEmbed::dino();
    auto frame = [&] {
        Tensor o = mha.forward(q, k, v, ctx, SeqLayout::seq_first, &kpm, nullptr);
        Tensor n = ln.forward_add(o, q, ctx);
        Tensor s = softmax(n, ctx);
        Tensor g = gelu(s, ctx);
        Tensor p = pe.forward(nullptr, 1, 6, 9, ctx);
        Tensor e = query_sine_embed(q.reshape({9 * 3 * 8, 4}), ctx, 8);
        (void)g;
        (void)p;
        (void)e;
    };
    frame();
    CHECK(count_allocations([&] { frame(); frame(); }) == 0);
}

TEST_CASE("MultiheadAttention: a query whose keys are all masked outputs out_proj.bias", "[layer][attention]") {
    TensorFile f = TensorFile::open(golden_path("attention_mha_batchfirst_additive.safetensors"));
    WeightStore ws(f);
    MultiheadAttention mha;
    mha.load(ws, "attn", 24, 3);
    Tensor q = golden_input(f, "query"), k = golden_input(f, "key"), v = golden_input(f, "value");  // [2, L, 24]
    Tensor kpm = Tensor::zeros({2, k.dim(1)});
    for (int64_t j = 0; j < k.dim(1); ++j) kpm.data()[j] = 1.f;  // batch 0: every key padded
    Ctx ctx;
    Tensor o = mha.forward(q, k, v, ctx, SeqLayout::batch_first, &kpm, nullptr);
    Tensor bias = f.read_f32(*f.find("attn.out_proj.bias"));
    for (int64_t i = 0; i < q.dim(1); ++i)
        for (int64_t c = 0; c < 24; ++c) CHECK(o.data()[i * 24 + c] == bias.data()[c]);
    // batch 1 is unmasked: not the bias
    bool differs = false;
    for (int64_t c = 0; c < 24; ++c) differs |= o.data()[q.dim(1) * 24 + c] != bias.data()[c];
    CHECK(differs);
}

TEST_CASE("softmax layer: boolean and additive masks broadcast over leading dims", "[layer][attention]") {
    Ctx ctx;
    Tensor x = Tensor::empty({2, 3});
    for (int i = 0; i < 6; ++i) x.data()[i] = (float)i;
    Tensor mb = Tensor::zeros({3});
    mb.data()[1] = 1.f;  // mask the middle entry
    Tensor y = softmax(x, ctx, &mb, MaskKind::boolean);
    // rows [0, -, 2] and [3, -, 5]: softmax of (0, 2) = (1 / (1 + e^2), e^2 / (1 + e^2))
    const double a = 1.0 / (1.0 + std::exp(2.0));
    for (int r = 0; r < 2; ++r) {
        CHECK(y.data()[r * 3 + 0] == Approx(a).epsilon(1e-6));
        CHECK(y.data()[r * 3 + 1] == 0.f);
        CHECK(y.data()[r * 3 + 2] == Approx(1 - a).epsilon(1e-6));
    }
    Tensor ma = Tensor::zeros({2, 3});
    ma.data()[0] = -std::numeric_limits<float>::infinity();
    Tensor z = softmax(x, ctx, &ma, MaskKind::additive);
    CHECK(z.data()[0] == 0.f);
    Tensor bad = Tensor::zeros({2});
    CHECK_THROWS_AS(softmax(x, ctx, &bad), ShapeError);
}

TEST_CASE("attention layers reject broken contracts", "[layer][attention]") {
    TensorFile f = TensorFile::open(golden_path("attention_msda_points_pad.safetensors"));
    WeightStore ws(f);
    MSDeformAttn at;
    at.load(ws, "attn", 64, 2, 4, 3);
    Ctx ctx;
    int64_t hw[8] = {17, 23, 9, 12, 3, 1, 1, 1};
    MsdaLevels lv = MsdaLevels::from_hw(hw, 4);
    Tensor q = Tensor::zeros({2, 5, 64}), ref = Tensor::zeros({2, 5, 4, 2}), x = Tensor::zeros({2, lv.tokens(), 64});
    CHECK_NOTHROW(at.forward(q, ref, x, lv, nullptr, ctx));
    Tensor x_short = Tensor::zeros({2, lv.tokens() - 1, 64});
    CHECK_THROWS_AS(at.forward(q, ref, x_short, lv, nullptr, ctx), ShapeError);
    Tensor ref3 = Tensor::zeros({2, 5, 4, 3});
    CHECK_THROWS_AS(at.forward(q, ref3, x, lv, nullptr, ctx), ShapeError);
    Tensor pm = Tensor::zeros({2, 7});
    CHECK_THROWS_AS(at.forward(q, ref, x, lv, &pm, ctx), ShapeError);
    MsdaLevels lv3 = MsdaLevels::from_hw(hw, 3);
    CHECK_THROWS_AS(at.forward(q, ref, x, lv3, nullptr, ctx), ShapeError);
    int64_t bad_hw[2] = {0, 4};
    CHECK_THROWS_AS(MsdaLevels::from_hw(bad_hw, 1), ShapeError);
    // wrong weight shapes are reported as bad input naming the tensor
    MSDeformAttn wrong;
    CHECK_THROWS_AS(wrong.load(ws, "attn", 64, 4, 4, 3), InputError);

    TensorFile fm = TensorFile::open(golden_path("attention_mha_seqfirst_masks.safetensors"));
    WeightStore wm(fm);
    MultiheadAttention mha;
    mha.load(wm, "attn", 32, 4);
    Tensor a = Tensor::zeros({9, 3, 32}), b = Tensor::zeros({13, 3, 32}), kpm_bad = Tensor::zeros({3, 12});
    CHECK_NOTHROW(mha.forward(a, b, b, ctx));
    CHECK_THROWS_AS(mha.forward(a, b, b, ctx, SeqLayout::seq_first, &kpm_bad), ShapeError);
    Tensor am_bad = Tensor::zeros({9, 12});
    CHECK_THROWS_AS(mha.forward(a, b, b, ctx, SeqLayout::seq_first, nullptr, &am_bad), ShapeError);
    Tensor b_other_batch = Tensor::zeros({13, 2, 32});
    CHECK_THROWS_AS(mha.forward(a, b_other_batch, b_other_batch, ctx), ShapeError);

    GroupNorm gn;
    CHECK_THROWS_AS(gn.load(wm, "nothing", 3, 32), ShapeError);
}

TEST_CASE("positional encodings: hand-checked values", "[layer][attention]") {
    Ctx ctx;
    // DINO sine, 1x2 map without padding: x_embed = (1, 2) / (2 + 1e-6) * 2pi; channel F (x, k = 0)
    // = sin(x / T^0) and channel F + 1 = cos(x / T^(0)) (pair 0/1 share the frequency 1).
    SinePosEmbed pe = SinePosEmbed::dino();
    pe.num_feats = 4;
    Tensor p = pe.forward(nullptr, 1, 1, 2, ctx);  // [1, 8, 1, 2]
    const double x0 = 1.0 / (2.0 + 1e-6) * 2 * M_PI, x1 = 2.0 / (2.0 + 1e-6) * 2 * M_PI;
    CHECK(p.data()[4 * 2 + 0] == Approx(std::sin(x0)).margin(1e-6));
    CHECK(p.data()[4 * 2 + 1] == Approx(std::sin(x1)).margin(1e-6));
    CHECK(p.data()[5 * 2 + 0] == Approx(std::cos(x0)).margin(1e-6));
    // channel F + 2 (k = 2): frequency 20^(2/4)
    CHECK(p.data()[6 * 2 + 1] == Approx(std::sin(x1 / std::sqrt(20.0))).margin(1e-6));
    // y channels: one row, y_embed = 1 / (1 + 1e-6) * 2pi
    CHECK(p.data()[0] == Approx(std::sin(1.0 / (1.0 + 1e-6) * 2 * M_PI)).margin(1e-6));
    // query sine embed of (x, y) = (0.25, 0.5): block 0 is y: sin(0.5 * 2pi) ~ 0, cos(...) = -1
    Tensor pos = Tensor::empty({1, 2});
    pos.data()[0] = 0.25f;
    pos.data()[1] = 0.5f;
    Tensor e = query_sine_embed(pos, ctx, 4, 10000.f);
    CHECK(e.data()[0] == Approx(0.0).margin(1e-6));
    CHECK(e.data()[1] == Approx(-1.0).margin(1e-6));
    CHECK(e.data()[4] == Approx(1.0).margin(1e-6));  // x block: sin(0.25 * 2pi) = 1
}
