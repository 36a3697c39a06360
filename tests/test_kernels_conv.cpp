// conv2d_nchw_f32 (implicit GEMM, 1x1 path, Winograd F(4x4,3x3)) against its naive twin
// conv2d_nchw_f32_ref, for every micro-kernel family compiled into this build (scalar always).
#include <catch.hpp>

#include <cmath>
#include <cstring>
#include <random>
#include <utility>
#include <vector>

#include "alloc_counter.h"
#include "kernel_test_util.h"
#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_phased.h"
#include "engine/kernels/winograd.h"
#include "engine/parallel.h"

using namespace p3d;
using testutil::isas;
using testutil::rnd;
using testutil::rel_err;

namespace {

struct Case {
    Conv2dGeom g;
    int n, h, w;
};


struct Run {
    std::vector<float> x, w, bias, res, ref;
};

Run make_run(const Case& c, bool use_bias, bool use_res, Act act, uint32_t seed) {
    Conv2dShape s{c.g, c.n, c.h, c.w};
    Run r;
    r.x = rnd((size_t)c.n * c.g.cin * c.h * c.w, seed);
    r.w = rnd((size_t)c.g.cout * (c.g.cin / c.g.groups) * c.g.kh * c.g.kw, seed + 1);
    const size_t ny = (size_t)c.n * c.g.cout * s.oh() * s.ow();
    if (use_bias) r.bias = rnd(c.g.cout, seed + 2);
    if (use_res) r.res = rnd(ny, seed + 3);
    r.ref.assign(ny, 0.f);
    conv2d_nchw_f32_ref(s, r.x.data(), r.w.data(), use_bias ? r.bias.data() : nullptr,
                        use_res ? r.res.data() : nullptr, act, r.ref.data());
    return r;
}

std::vector<float> run_fast(const Case& c, const Run& r, const PackedConv& pc, Act act, bool exact, Arena& arena) {
    Conv2dShape s{c.g, c.n, c.h, c.w};
    std::vector<float> y(r.ref.size(), std::nanf(""));
    conv2d_nchw_f32(s, r.x.data(), pc, r.bias.empty() ? nullptr : r.bias.data(), r.res.empty() ? nullptr : r.res.data(),
                    act, y.data(), arena, exact);
    return y;
}

Conv2dGeom geom(int cin, int cout, int k, int s, int p, int d = 1, int groups = 1) {
    Conv2dGeom g;
    g.cin = cin, g.cout = cout, g.kh = g.kw = k, g.sh = g.sw = s, g.ph = g.pw = p, g.dh = g.dw = d, g.groups = groups;
    return g;
}

// Awkward shapes: channels not multiples of 16, 1-pixel maps and outputs, odd sizes, stride 2,
// dilation 2, padding, groups (DCN's 4) and depthwise, batch 2, K above one K-block (384 packed, 640 read in place).
std::vector<Case> sweep() {
    std::vector<Case> v;
    v.push_back({geom(3, 17, 7, 2, 3), 1, 23, 19});  // stem-like 7x7/2
    v.push_back({geom(19, 33, 3, 1, 1), 2, 9, 11});
    v.push_back({geom(16, 20, 1, 1, 0), 1, 1, 1});   // 1-pixel map
    v.push_back({geom(24, 40, 1, 2, 0), 2, 7, 9});   // strided 1x1
    v.push_back({geom(17, 15, 3, 2, 1), 2, 8, 8});   // stride 2
    v.push_back({geom(8, 12, 3, 1, 2, 2), 1, 10, 7});  // dilation 2
    v.push_back({geom(16, 16, 3, 1, 1, 1, 4), 1, 6, 6});  // groups 4
    v.push_back({geom(12, 12, 3, 1, 1, 1, 12), 2, 5, 5});  // depthwise
    v.push_back({geom(5, 7, 3, 1, 0), 1, 3, 3});     // 1-pixel output
    v.push_back({geom(50, 30, 3, 1, 1), 1, 8, 8});   // K = 450: two K-blocks
    v.push_back({geom(400, 29, 1, 1, 0), 1, 6, 5});  // 1x1, K = 400
    v.push_back({geom(33, 47, 3, 1, 1), 1, 37, 3});  // more columns than one block, odd
    v.push_back({geom(5, 9, 3, 2, 1), 1, 9, 81});    // stride 2, output rows wider than a panel (41)
    v.push_back({geom(3, 6, 1, 2, 0), 2, 3, 131});   // strided 1x1, 66-wide output rows
    v.push_back({geom(3, 8, 7, 2, 3), 1, 6, 97});    // stem-like, 49-wide output rows
    // 1x1 stride 1 with whole panels: B read in place (no packing), also across K-blocks,
    // groups and images; and a map whose last panel is partial (packed) next to in-place blocks
    v.push_back({geom(40, 24, 1, 1, 0), 2, 16, 64});
    v.push_back({geom(700, 20, 1, 1, 0), 1, 8, 24});  // K = 700: two in-place K-blocks
    v.push_back({geom(32, 48, 1, 1, 0, 1, 4), 1, 12, 40});
    v.push_back({geom(20, 30, 1, 1, 0), 1, 10, 70});
    Conv2dGeom a = geom(9, 13, 1, 1, 0);
    a.kh = 5, a.kw = 3, a.sh = 1, a.sw = 2, a.ph = 2, a.pw = 1;  // asymmetric kernel/stride/pad
    v.push_back({a, 1, 13, 6});
    Conv2dGeom wide = geom(3, 5, 1, 1, 0);
    wide.kw = 17, wide.pw = 8, wide.sw = 2;  // a 1x17 kernel, stride 2, wide padding
    v.push_back({wide, 1, 4, 45});
    return v;
}

struct Epilogue {
    bool bias, res;
    Act act;
};
const Epilogue kEpis[] = {{false, false, Act::none}, {true, false, Act::none}, {true, true, Act::relu},
                          {false, true, Act::relu}};

}  // namespace

TEST_CASE("conv2d fast path matches the naive twin on awkward shapes, every ISA", "[kernel][conv]") {
    set_num_threads(2);
    Arena arena;
    const auto cases = sweep();
    for (size_t ci = 0; ci < cases.size(); ++ci) {
        const Case& c = cases[ci];
        for (int ei = 0; ei < 4; ++ei) {
            // reduced: bias + residual + ReLU and one rotating epilogue per shape
            if (testutil::reduced_shapes() && ei != 2 && ei != (int)(ci % 4)) continue;
            const Epilogue& ep = kEpis[ei];
            Run r = make_run(c, ep.bias, ep.res, ep.act, 100 + (uint32_t)ci * 10 + ei);
            for (KernelIsa isa : isas()) {
                PackedConv pc = conv2d_pack(c.g, r.w.data(), isa, WinoMode::never);
                auto y = run_fast(c, r, pc, ep.act, false, arena);
                INFO("case " << ci << " epilogue " << ei << " isa " << isa_name(isa));
                CHECK(rel_err(y, r.ref) < 2e-6);
            }
        }
    }
}

// The phased path (phase-split input read in place, widened output) must give exactly the
// implicit GEMM's numbers: same k order, same K-blocks, same epilogue. Both are run directly here,
// whatever conv2d_nchw_f32 would pick, on the sweep plus strides 3, dilation with stride, and
// maps whose widened grid is mostly waste.
TEST_CASE("phased conv is bit-identical to the implicit GEMM, every ISA", "[kernel][conv][phased]") {
    set_num_threads(2);
    Arena arena;
    auto cases = sweep();
    cases.push_back({geom(10, 18, 3, 3, 1), 2, 17, 20});     // stride 3: 9 phases
    cases.push_back({geom(12, 16, 3, 2, 2, 2), 1, 15, 22});  // dilation 2 with stride 2
    cases.push_back({geom(6, 20, 5, 1, 2), 1, 2, 3});        // tiny map, widened 2x
    cases.push_back({geom(80, 33, 3, 1, 1), 1, 21, 40});     // K = 720: two K-blocks, partial panels
    cases.push_back({geom(16, 24, 3, 1, 1), 2, 20, 40});     // stride 1, batch 2
    cases.push_back({geom(256, 40, 1, 2, 0), 1, 10, 34});    // a wide strided 1x1 (the phased kind)
    cases.push_back({geom(3, 20, 7, 2, 3), 1, 30, 70});      // the stem's geometry
    // output rows of whole 32-column panels: y written directly by the kernel on every ISA
    cases.push_back({geom(16, 24, 3, 1, 1), 1, 9, 64});      // one K-block
    cases.push_back({geom(80, 33, 3, 1, 1), 2, 6, 32});      // K = 720: partial sums live in y
    cases.push_back({geom(8, 16, 3, 2, 1), 1, 10, 128});     // strided, OW = 64
    int phased_picked = 0, in_place_runs = 0, in_place_refused = 0;
    for (size_t ci = 0; ci < cases.size(); ++ci) {
        const Case& c = cases[ci];
        Conv2dShape s{c.g, c.n, c.h, c.w};
        phased_picked += conv2d_phased_applies(s);
        for (int ei = 0; ei < 4; ++ei) {
            // reduced: bias + residual + ReLU and one rotating epilogue per shape
            if (testutil::reduced_shapes() && ei != 2 && ei != (int)(ci % 4)) continue;
            const Epilogue& ep = kEpis[ei];
            Run r = make_run(c, ep.bias, ep.res, ep.act, 300 + (uint32_t)ci * 10 + ei);
            const float* b = r.bias.empty() ? nullptr : r.bias.data();
            const float* res = r.res.empty() ? nullptr : r.res.data();
            for (KernelIsa isa : isas()) {
                PackedConv pc = conv2d_pack(c.g, r.w.data(), isa, WinoMode::never);
                std::vector<float> yp(r.ref.size(), std::nanf("")), yg(r.ref.size(), std::nanf(""));
                conv2d_phased_f32(s, r.x.data(), pc, b, res, ep.act, yp.data(), arena);
                conv2d_implicit_gemm_f32(s, r.x.data(), pc, b, res, ep.act, yg.data(), arena);
                INFO("case " << ci << " epilogue " << ei << " isa " << isa_name(isa));
                CHECK(std::memcmp(yp.data(), yg.data(), yp.size() * 4) == 0);
                CHECK(rel_err(yp, r.ref) < 2e-6);
                if (res && conv2d_phased_in_place_ok(s, isa)) {  // y over its own residual (residual blocks)
                    std::vector<float> yi = r.res;
                    conv2d_phased_f32(s, r.x.data(), pc, b, yi.data(), ep.act, yi.data(), arena);
                    CHECK(std::memcmp(yi.data(), yg.data(), yi.size() * 4) == 0);
                    ++in_place_runs;
                } else if (res) {
                    ++in_place_refused;
                }
            }
        }
    }
    CHECK(phased_picked >= 5);  // conv2d_nchw_f32 runs these on this path (the rest: tiny maps)
    CHECK(in_place_runs >= (testutil::reduced_shapes() ? 10 : 20));
    CHECK(in_place_refused >= 2);  // direct output with two K-blocks (K = 720) on every ISA
    CHECK(phased_picked < (int)cases.size());  // and some on the packed im2col path
}

// Residual blocks write the sum over the dying shortcut (y == residual) whenever the kernel says it
// may: the result must be exactly the out-of-place one.
TEST_CASE("conv2d over its own residual, wherever residual_in_place_ok allows it", "[kernel][conv]") {
    set_num_threads(2);
    Arena arena;
    auto cases = sweep();
    cases.push_back({geom(64, 64, 3, 1, 1), 1, 24, 24});  // Winograd in auto mode
    int allowed = 0;
    for (size_t ci = 0; ci < cases.size(); ++ci) {
        const Case& c = cases[ci];
        Conv2dShape s{c.g, c.n, c.h, c.w};
        Run r = make_run(c, true, true, Act::relu, 700 + (uint32_t)ci);
        for (WinoMode wm : {WinoMode::never, WinoMode::auto_}) {
            PackedConv pc = conv2d_pack(c.g, r.w.data(), KernelIsa::best, wm);
            if (!conv2d_residual_in_place_ok(s, pc, false)) continue;
            ++allowed;
            auto y = run_fast(c, r, pc, Act::relu, false, arena);
            std::vector<float> yi = r.res;
            conv2d_nchw_f32(s, r.x.data(), pc, r.bias.data(), yi.data(), Act::relu, yi.data(), arena, false);
            INFO("case " << ci);
            CHECK(std::memcmp(yi.data(), y.data(), y.size() * 4) == 0);
        }
    }
    CHECK(allowed >= 10);
}

TEST_CASE("phased conv cost rule: stride 1, the stem, strided convs with whole-panel rows", "[kernel][conv][phased]") {
    auto applies = [](Conv2dGeom g, int h, int w) { return conv2d_phased_applies(Conv2dShape{g, 1, h, w}); };
    CHECK(applies(geom(256, 256, 3, 1, 1), 54, 96));        // ResNet layer3 3x3
    CHECK(applies(geom(3, 64, 7, 2, 3), 864, 1536));        // the stem: im2col duplicates 12x
    CHECK(applies(geom(1024, 2048, 1, 2, 0), 54, 96));      // 5 MB copy: stays in cache
    // output rows of 192 = whole panels on every ISA: y written directly, no compaction
    CHECK(applies(geom(256, 512, 1, 2, 0), 216, 384));      // 21 MB strided copy
    CHECK(applies(geom(128, 128, 3, 2, 1), 216, 384));      // 43 MB strided copy
    CHECK(applies(geom(64, 128, 1, 2, 0), 216, 384));       // thin strided 1x1
    CHECK_FALSE(applies(geom(128, 128, 3, 2, 1), 432, 768));  // 172 MB copy: over the memory cap
    CHECK_FALSE(applies(geom(256, 512, 3, 2, 1), 20, 20));    // 3x3/2, rows of 10: widened, packed
    CHECK_FALSE(applies(geom(64, 128, 1, 2, 0), 20, 20));     // thin strided 1x1, rows of 10: packed
    CHECK_FALSE(applies(geom(64, 64, 1, 1, 0), 20, 20));    // plain 1x1: read in place already
    CHECK_FALSE(applies(geom(8, 8, 3, 1, 1), 4, 4));        // widened grid wastes 2 of 6 columns
    CHECK_FALSE(applies(geom(64, 64, 3, 1, 1), 512, 512));  // 64 MB copy: over the memory cap
}

TEST_CASE("conv2d: weights with a zero-padded last panel and cout < MR", "[kernel][conv]") {
    Arena arena;
    Case c{geom(7, 1, 3, 1, 1), 1, 4, 4};
    Run r = make_run(c, true, false, Act::relu, 7);
    for (KernelIsa isa : isas()) {
        auto y = run_fast(c, r, conv2d_pack(c.g, r.w.data(), isa, WinoMode::never), Act::relu, false, arena);
        CHECK(rel_err(y, r.ref) < 2e-6);
    }
}

// Winograd is a different arithmetic: its error vs the exact sum grows with the tile transform's
// constants (F(4x4): up to 8 and 1/24; F(6x6): up to 32 and 1/90) and with cin. Documented bounds
// (docs/perf.md), max abs error over the output's max |value|, inputs in [-1, 1]: F(4x4) 2e-5 for
// cin <= 128 and 6e-5 up to 400; F(6x6) 3e-5 and 9e-5.
TEST_CASE("winograd F(4x4,3x3) and F(6x6,3x3) match the naive twin within their tolerance", "[kernel][conv][winograd]") {
    set_num_threads(2);
    Arena arena;
    std::vector<Case> cases = {
        {geom(32, 40, 3, 1, 1), 1, 16, 16},  // exact tiles
        {geom(33, 35, 3, 1, 1), 2, 11, 13},  // partial tiles, batch 2
        {geom(17, 19, 3, 1, 0), 1, 9, 6},    // no padding
        {geom(8, 5, 3, 1, 2), 1, 1, 1},      // 1-pixel input, big padding
        {geom(128, 64, 3, 1, 1), 1, 12, 20},
        {geom(400, 16, 3, 1, 1), 1, 5, 7},   // K-blocked input transform
        {geom(32, 24, 3, 1, 1), 2, 9, 70},   // wide rows: vector output runs, quads across rows/images
        {geom(36, 33, 3, 1, 1), 1, 14, 67},  // partial last tile column, odd channels
        {geom(34, 37, 3, 1, 1), 1, 18, 97},  // F(6x6): 16 tiles in a row plus one, two-run groups
        {geom(40, 20, 3, 1, 1), 3, 7, 6},    // F(6x6): one tile per row and image, batch 3
        // tail sharing on 2 threads: 144 (F(6x6)) / 336 (F(4x4)) tiles, each thread's range ending
        // in a part-filled one-vector panel at AVX-512 and AVX2; 25 tiles for the scalar kernels
        {geom(32, 36, 3, 1, 1), 1, 54, 96},
        {geom(16, 24, 3, 1, 1), 1, 20, 20},
        // dilated: tiles per output phase, input samples D apart
        {geom(32, 40, 3, 1, 2, 2), 1, 16, 16},     // dilation 2, every phase whole
        {geom(32, 24, 3, 1, 2, 2), 1, 12, 70},     // dilation 2, wide rows (no vector output runs)
        {geom(33, 35, 3, 1, 6, 6), 2, 23, 29},     // dilation 6, phases of unequal size, batch 2
        {geom(40, 36, 3, 1, 1, 3), 1, 14, 31},     // padding below the dilation: smaller output
        {geom(36, 40, 3, 1, 18, 18), 1, 54, 40},   // ASPP's dilation 18: most taps in the padding
    };
    for (size_t ci = 0; ci < cases.size(); ++ci) {
        const Case& c = cases[ci];
        REQUIRE(winograd_qualifies(c.g));
        for (int ei = 0; ei < 4; ++ei) {
            // reduced: bias + residual + ReLU and one rotating epilogue per shape
            if (testutil::reduced_shapes() && ei != 2 && ei != (int)(ci % 4)) continue;
            const Epilogue& ep = kEpis[ei];
            Run r = make_run(c, ep.bias, ep.res, ep.act, 500 + (uint32_t)ci * 10 + ei);
            for (KernelIsa isa : isas())
                for (int tile : {4, 6}) {
                    PackedConv pc = conv2d_pack(c.g, r.w.data(), isa, WinoMode::always, WinoWeights::both, tile);
                    REQUIRE(pc.wino_tile == tile);
                    Conv2dShape s{c.g, c.n, c.h, c.w};
                    REQUIRE(conv2d_uses_winograd(s, pc, false));
                    auto y = run_fast(c, r, pc, ep.act, false, arena);
                    INFO("case " << ci << " epilogue " << ei << " isa " << isa_name(isa) << " tile " << tile);
                    double e = rel_err(y, r.ref);
                    CHECK(e < (c.g.cin > 128 ? 6e-5 : 2e-5) * (tile == 6 ? 1.5 : 1));
                    // and it is a real approximation of the same conv, not the direct path in
                    // disguise (the direct path is within 2e-6; Winograd's error is above rounding)
                    if (c.g.cin >= 32) CHECK(e > 1e-8);
                }
        }
    }
}

TEST_CASE("winograd cost rule: channels, map size and dilated tiles' fill", "[kernel][conv][winograd]") {
    auto pays = [](int c, int d, int h, int w) { return winograd_pays(Conv2dShape{geom(c, c, 3, 1, d, d), 1, h, w}, 4); };
    CHECK(pays(256, 1, 54, 96));
    CHECK_FALSE(pays(16, 1, 54, 96));  // thin: the transforms outweigh the saved FMAs
    CHECK_FALSE(pays(256, 1, 7, 7));   // tiny map
    CHECK(pays(512, 6, 54, 96));       // ASPP's dilations: 16, 8 and 8 outputs per 16-output tile
    CHECK(pays(512, 12, 54, 96));
    CHECK(pays(512, 18, 54, 96));
    CHECK_FALSE(pays(256, 40, 54, 96));  // ~3 outputs per tile
    // F(6x6): 36-output tiles; 6/16 filled is the same bound
    auto pays6 = [](int c, int h, int w) { return winograd_pays(Conv2dShape{geom(c, c, 3, 1, 1, 1), 1, h, w}, 6); };
    CHECK(pays6(256, 54, 96));
    CHECK(pays6(64, 8, 8));         // 64 outputs in 4 tiles of 36: 44 % filled
    CHECK_FALSE(pays6(256, 1, 96));  // one row: a sixth of every tile filled
    CHECK_FALSE(pays6(256, 7, 7));  // 49 outputs: below the 64-pixel floor
    CHECK_FALSE(pays6(16, 54, 96));
    // the tile: F(6x6) for undilated convs whose U stays <= 32 MB, F(4x4) otherwise
    CHECK(winograd_choose_tile(geom(256, 256, 3, 1, 1)) == 6);
    CHECK(winograd_choose_tile(geom(64, 64, 3, 1, 1)) == 6);
    CHECK(winograd_choose_tile(geom(256, 512, 3, 1, 1)) == 6);
    CHECK(winograd_choose_tile(geom(512, 512, 3, 1, 1)) == 4);
    CHECK(winograd_choose_tile(geom(64, 64, 3, 1, 2, 2)) == 4);
    CHECK(conv2d_pack(geom(64, 64, 3, 1, 1), std::vector<float>(64 * 64 * 9, 0.f).data()).wino_tile == 6);
    CHECK(winograd_qualifies(geom(8, 8, 3, 1, 2, 2)));
    CHECK_FALSE(winograd_qualifies(geom(8, 8, 3, 2, 1, 1)));  // stride 2
    Conv2dGeom g = geom(8, 8, 3, 1, 2, 2);
    g.dw = 1;  // unequal dilations
    CHECK_FALSE(winograd_qualifies(g));
}

TEST_CASE("exact forbids winograd: bit-identical to the direct path", "[kernel][conv][winograd]") {
    set_num_threads(2);
    Arena arena;
    Case c{geom(64, 64, 3, 1, 1), 1, 24, 24};
    Run r = make_run(c, true, true, Act::relu, 77);
    PackedConv aut = conv2d_pack(c.g, r.w.data(), KernelIsa::best, WinoMode::auto_);
    PackedConv nev = conv2d_pack(c.g, r.w.data(), KernelIsa::best, WinoMode::never);
    Conv2dShape s{c.g, c.n, c.h, c.w};
    REQUIRE(conv2d_uses_winograd(s, aut, false));  // this shape pays, so auto picks Winograd
    CHECK_FALSE(conv2d_uses_winograd(s, aut, true));
    auto ye = run_fast(c, r, aut, Act::relu, true, arena);
    auto yd = run_fast(c, r, nev, Act::relu, false, arena);
    auto yw = run_fast(c, r, aut, Act::relu, false, arena);
    CHECK(std::memcmp(ye.data(), yd.data(), ye.size() * 4) == 0);
    CHECK(std::memcmp(yw.data(), yd.data(), yw.size() * 4) != 0);
    CHECK(rel_err(ye, r.ref) < 2e-6);
}

TEST_CASE("conv2d outputs are bit-identical for 1, 2 and 3 threads", "[kernel][conv][threads]") {
    Arena arena;
    std::vector<Case> cases = {{geom(35, 70, 3, 1, 1), 2, 19, 23},  // direct + winograd
                               {geom(64, 96, 1, 1, 0), 1, 17, 31},
                               {geom(48, 40, 1, 1, 0), 2, 16, 32},  // in-place B
                               {geom(16, 16, 3, 2, 1, 1, 4), 1, 15, 15},
                               // Winograd job grids that change with the thread count: 300 tiles
                               // (T <= 128 for 1 thread, <= 256 for 2 and 3) and a U over 16 MB
                               // (output channels split into 2 or 4 ranges)
                               {geom(40, 36, 3, 1, 1), 1, 40, 120},
                               {geom(352, 352, 3, 1, 1), 1, 8, 12},
                               // tail sharing (2 and 3 threads, not 1): see the naive-twin test
                               {geom(32, 36, 3, 1, 1), 1, 54, 96},
                               {geom(16, 24, 3, 1, 1), 1, 20, 20},
                               {geom(40, 36, 3, 1, 4, 4), 2, 21, 26}};  // dilated Winograd
    for (size_t ci = 0; ci < cases.size(); ++ci) {
        const Case& c = cases[ci];
        Run r = make_run(c, true, true, Act::relu, 900 + (uint32_t)ci);
        for (KernelIsa isa : isas())
            for (auto [wm, tile] : {std::pair{WinoMode::never, 0}, std::pair{WinoMode::always, 4}, std::pair{WinoMode::always, 6}}) {
                PackedConv pc = conv2d_pack(c.g, r.w.data(), isa, wm, WinoWeights::both, tile);
                std::vector<float> y1;
                for (int t : {1, 2, 3}) {
                    set_num_threads(t);
                    auto y = run_fast(c, r, pc, Act::relu, false, arena);
                    if (t == 1)
                        y1 = y;
                    else
                        CHECK(std::memcmp(y.data(), y1.data(), y.size() * 4) == 0);
                }
            }
    }
    set_num_threads(2);
}

TEST_CASE("conv2d makes no heap allocation after the first call", "[kernel][conv][alloc]") {
    set_num_threads(2);
    Arena arena;
    // direct, Winograd with stored U, Winograd with U rebuilt per call (arena scratch)
    for (auto [wm, store] : {std::pair{WinoMode::never, WinoWeights::both}, std::pair{WinoMode::always, WinoWeights::both},
                             std::pair{WinoMode::auto_, WinoWeights::per_call}}) {
        Case c{geom(40, 48, 3, 1, 1), 1, 20, 20};
        Run r = make_run(c, true, false, Act::relu, 5);
        PackedConv pc = conv2d_pack(c.g, r.w.data(), KernelIsa::best, wm, store);
        if (store == WinoWeights::per_call) REQUIRE(conv2d_uses_winograd(Conv2dShape{c.g, c.n, c.h, c.w}, pc, false));
        std::vector<float> y(r.ref.size());
        Conv2dShape s{c.g, c.n, c.h, c.w};
        auto call = [&] { conv2d_nchw_f32(s, r.x.data(), pc, r.bias.data(), nullptr, Act::relu, y.data(), arena, false); };
        call();
        long n = count_allocations([&] {
            call();
            call();
        });
        CHECK(n == 0);
    }
}

TEST_CASE("winograd weight policies: per-call, stored and both give identical outputs", "[kernel][conv][winograd]") {
    set_num_threads(2);
    Arena arena;
    for (KernelIsa isa : isas())
      for (int tile : {4, 6}) {
        INFO("isa " << isa_name(isa) << " tile " << tile);
        Case c{geom(40, 33, 3, 1, 1), 2, 14, 19};
        Run r = make_run(c, true, true, Act::relu, 4242);
        PackedConv both = conv2d_pack(c.g, r.w.data(), isa, WinoMode::auto_, WinoWeights::both, tile);
        PackedConv per = conv2d_pack(c.g, r.w.data(), isa, WinoMode::auto_, WinoWeights::per_call, tile);
        PackedConv sto = conv2d_pack(c.g, r.w.data(), isa, WinoMode::auto_, WinoWeights::stored, tile);
        PackedConv none = conv2d_pack(c.g, r.w.data(), isa, WinoMode::auto_, WinoWeights::none, tile);
        // what each keeps
        CHECK((both.packed.defined() && both.wino.defined()));
        CHECK((per.packed.defined() && !per.wino.defined()));
        CHECK((!sto.packed.defined() && sto.wino.defined()));
        CHECK((none.packed.defined() && !none.wino.defined()));
        Conv2dShape s{c.g, c.n, c.h, c.w};
        CHECK(conv2d_uses_winograd(s, per, false));
        CHECK_FALSE(conv2d_uses_winograd(s, none, false));
        // stored U is exactly what a per-call rebuild produces
        std::vector<float> u((size_t)winograd_u_floats(per));
        winograd_build_u(per, u.data());
        REQUIRE(u.size() == (size_t)both.wino.numel());
        CHECK(std::memcmp(u.data(), both.wino.data(), u.size() * 4) == 0);
        auto yb = run_fast(c, r, both, Act::relu, false, arena);
        auto yp = run_fast(c, r, per, Act::relu, false, arena);
        auto ys = run_fast(c, r, sto, Act::relu, false, arena);
        CHECK(std::memcmp(yb.data(), yp.data(), yb.size() * 4) == 0);
        CHECK(std::memcmp(yb.data(), ys.data(), yb.size() * 4) == 0);
        CHECK(rel_err(yp, r.ref) < (tile == 6 ? 3e-5 : 2e-5));
        // exact: per-call and none run the direct path; stored cannot and says so
        auto ype = run_fast(c, r, per, Act::relu, true, arena);
        auto yne = run_fast(c, r, none, Act::relu, false, arena);
        CHECK(std::memcmp(ype.data(), yne.data(), ype.size() * 4) == 0);
        CHECK(rel_err(yne, r.ref) < 2e-6);
        std::vector<float> y(yb.size());
        CHECK_THROWS_WITH(conv2d_nchw_f32(s, r.x.data(), sto, r.bias.data(), r.res.data(), Act::relu, y.data(), arena, true),
                          Catch::Contains("Winograd-only"));
        // a map too small for Winograd to pay: per-call takes the direct path, stored still Winograd
        Conv2dShape tiny{c.g, 1, 5, 6};
        CHECK_FALSE(conv2d_uses_winograd(tiny, per, false));
        CHECK(conv2d_uses_winograd(tiny, sto, false));
    }
}
