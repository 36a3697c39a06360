// conv2d_small_cout_f32 (direct conv for cout <= 8) against the naive twin conv2d_nchw_f32_ref
// (tolerance) and the implicit-GEMM path conv2d_implicit_gemm_f32 (bit-exact: same FMA order),
// for every micro-kernel family compiled into this build (scalar always). Fixed seeds.
#include <catch.hpp>

#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "alloc_counter.h"
#include "kernel_test_util.h"
#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_small.h"
#include "engine/parallel.h"

using namespace p3d;
using testutil::isas;
using testutil::rnd;
using testutil::rel_err;

namespace {

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

Conv2dGeom geom(int cin, int cout, int k, int p, int d = 1) {
    Conv2dGeom g;
    g.cin = cin, g.cout = cout, g.kh = g.kw = k, g.ph = g.pw = p, g.dh = g.dw = d;
    return g;
}

struct Epilogue {
    bool bias, res;
    Act act;
};
const Epilogue kEpis[] = {{false, false, Act::none}, {true, false, Act::none}, {true, true, Act::relu},
                          {false, true, Act::relu}};

struct Run {
    Conv2dShape s;
    Epilogue ep{};
    std::vector<float> x, w, bias, res, ref;
    const float* b() const { return bias.empty() ? nullptr : bias.data(); }
    const float* r() const { return res.empty() ? nullptr : res.data(); }
    size_t ny() const { return (size_t)s.n * s.g.cout * s.oh() * s.ow(); }
};

Run make_run(const Conv2dShape& s, const Epilogue& ep, uint32_t seed, bool with_ref = true) {
    Run r;
    r.s = s;
    r.ep = ep;
    r.x = rnd((size_t)s.n * s.g.cin * s.h * s.w, seed);
    r.w = rnd((size_t)s.g.cout * s.g.cin * s.g.kh * s.g.kw, seed + 1);
    if (ep.bias) r.bias = rnd(s.g.cout, seed + 2);
    if (ep.res) r.res = rnd(r.ny(), seed + 3);
    if (with_ref) {
        r.ref.assign(r.ny(), 0.f);
        conv2d_nchw_f32_ref(s, r.x.data(), r.w.data(), r.b(), r.r(), ep.act, r.ref.data());
    }
    return r;
}

std::vector<float> run_small(const Run& r, const PackedConv& pc) {
    std::vector<float> y(r.ny(), std::nanf(""));
    conv2d_small_cout_f32(r.s, r.x.data(), pc, r.b(), r.r(), r.ep.act, y.data());
    return y;
}

std::vector<float> run_gemm(const Run& r, const PackedConv& pc, Arena& arena) {
    std::vector<float> y(r.ny(), std::nanf(""));
    conv2d_implicit_gemm_f32(r.s, r.x.data(), pc, r.b(), r.r(), r.ep.act, y.data(), arena);
    return y;
}

// The reference sums in another order without FMA: allow for K = cin*kh*kw terms of rounding.
double tolerance(const Conv2dGeom& g) { return 2e-6 * std::max(1.0, std::sqrt(g.cin * g.kh * g.kw / 64.0)); }

}  // namespace

TEST_CASE("conv2d_small_cout_applies: groups 1, stride 1, cout up to the threshold", "[kernel][conv][small]") {
    static_assert(kConv2dSmallCoutThreshold >= 3 && kConv2dSmallCoutThreshold <= kConv2dSmallCoutMax);
    for (int k : {1, 3, 5})
        for (int co = 1; co <= kConv2dSmallCoutThreshold; ++co) CHECK(conv2d_small_cout_applies(geom(64, co, k, 1, 2)));
    CHECK_FALSE(conv2d_small_cout_applies(geom(64, kConv2dSmallCoutThreshold + 1, 3, 1)));
    Conv2dGeom g = geom(64, 2, 3, 1);
    g.sh = 2;
    CHECK_FALSE(conv2d_small_cout_applies(g));
    g = geom(64, 2, 3, 1);
    g.sw = 2;
    CHECK_FALSE(conv2d_small_cout_applies(g));
    g = geom(64, 2, 3, 1);
    g.groups = 2;
    CHECK_FALSE(conv2d_small_cout_applies(g));
}

// Sweep: every compiled cout (1..8, so every threshold choice is covered), cin {1, 3, 17, 64},
// k {1, 3, 5}, pad {0, 1, 2}, dilation {1, 2}, maps 1x1 .. 33x40 (and 3x300 for cin 3: many
// column blocks), batch 2; the epilogue rotates through none / bias / bias+residual+ReLU /
// residual+ReLU. cin 64 (K up to 1600: several GEMM K-blocks) stops at 13x17 to keep it quick.
TEST_CASE("small-cout conv matches the naive twin and is bit-exact with the implicit GEMM, every ISA",
          "[kernel][conv][small]") {
    set_num_threads(2);
    Arena arena;
    const int sizes[][2] = {{1, 1}, {1, 7}, {5, 3}, {13, 17}, {33, 40}, {3, 300}};
    int idx = 0, ran = 0;
    for (int cout = 1; cout <= kConv2dSmallCoutMax; ++cout)
        for (int cin : {1, 3, 17, 64})
            for (int k : {1, 3, 5})
                for (int pad : {0, 1, 2})
                    for (int dil : {1, 2})
                        for (const auto& hw : sizes) {
                            Conv2dShape s{geom(cin, cout, k, pad, dil), 2, hw[0], hw[1]};
                            ++idx;
                            if (s.oh() <= 0 || s.ow() <= 0) continue;
                            if (testutil::reduced_shapes() && idx % 8 != 0) continue;
                            if ((cin == 64 && hw[0] * hw[1] > 13 * 17) || (hw[1] == 300 && cin != 3)) continue;
                            REQUIRE(conv2d_small_cout_applies(s.g) == (cout <= kConv2dSmallCoutThreshold));
                            const Epilogue& ep = kEpis[idx % 4];
                            Run r = make_run(s, ep, 1000u + (uint32_t)idx * 8);
                            for (KernelIsa isa : isas()) {
                                PackedConv pc = conv2d_pack(s.g, r.w.data(), isa, WinoMode::never);
                                auto y = run_small(r, pc);
                                auto yg = run_gemm(r, pc, arena);
                                INFO("cout " << cout << " cin " << cin << " k " << k << " pad " << pad << " dil "
                                             << dil << " " << hw[0] << "x" << hw[1] << " epilogue " << idx % 4
                                             << " isa " << isa_name(isa));
                                const double e = rel_err(y, r.ref);
                                if (!(e < tolerance(s.g))) CHECK(e < tolerance(s.g));
                                if (!same_bits(y, yg)) CHECK(same_bits(y, yg));
                            }
                            ++ran;
                        }
    CHECK(ran > (testutil::reduced_shapes() ? 170 : 1500));
}

TEST_CASE("small-cout conv: the CenterHead shape at 256x256, every ISA", "[kernel][conv][small]") {
    set_num_threads(2);
    Arena arena;
    const int hw = testutil::reduced_shapes() ? 128 : 256;  // reduced: still 8+ column blocks a row
    for (int cout : {1, 2, 3}) {
        Conv2dShape s{geom(64, cout, 3, 1), 1, hw, hw};
        Run r = make_run(s, kEpis[cout == 3 ? 2 : 1], 77 + cout);
        for (KernelIsa isa : isas()) {
            PackedConv pc = conv2d_pack(s.g, r.w.data(), isa, WinoMode::never);
            auto y = run_small(r, pc);
            INFO("cout " << cout << " isa " << isa_name(isa));
            CHECK(rel_err(y, r.ref) < tolerance(s.g));
            CHECK(same_bits(y, run_gemm(r, pc, arena)));
        }
    }
}

TEST_CASE("small-cout conv outputs are bit-identical for 1, 2 and 3 threads", "[kernel][conv][small][threads]") {
    std::vector<Conv2dShape> cases = {{geom(64, 3, 3, 1), 2, 37, 45},
                                      {geom(17, 1, 5, 2, 2), 2, 13, 70},
                                      {geom(3, 8, 1, 0), 1, 9, 33}};
    for (size_t ci = 0; ci < cases.size(); ++ci) {
        Run r = make_run(cases[ci], kEpis[2], 900 + (uint32_t)ci * 8, false);
        for (KernelIsa isa : isas()) {
            PackedConv pc = conv2d_pack(r.s.g, r.w.data(), isa, WinoMode::never);
            std::vector<float> y1;
            for (int t : {1, 2, 3}) {
                set_num_threads(t);
                auto y = run_small(r, pc);
                INFO("case " << ci << " isa " << isa_name(isa) << " threads " << t);
                if (t == 1)
                    y1 = y;
                else
                    CHECK(same_bits(y, y1));
            }
        }
    }
    set_num_threads(2);
}

TEST_CASE("small-cout conv makes no heap allocation", "[kernel][conv][small][alloc]") {
    for (int t : {1, 2}) {
        set_num_threads(t);
        Conv2dShape s{geom(64, 2, 3, 1), 1, 40, 40};
        Run r = make_run(s, kEpis[2], 5, false);
        PackedConv pc = conv2d_pack(s.g, r.w.data(), KernelIsa::best, WinoMode::never);
        std::vector<float> y(r.ny());
        auto call = [&] { conv2d_small_cout_f32(s, r.x.data(), pc, r.b(), r.r(), Act::relu, y.data()); };
        call();  // first threaded call: libgomp creates its team
        long n = count_allocations([&] {
            call();
            call();
        });
        INFO("threads " << t);
        CHECK(n == 0);
    }
    set_num_threads(2);
}
