// The bf16 conv path (conv2d_pack with Precision::bf16): the implicit GEMM over the bf16
// micro-kernel against its naive twin conv2d_nchw_bf16_ref, bit for bit, over 1x1 / strided /
// dilated / grouped / padded geometries, odd K (pair padding), K across K-blocks, batch,
// bias + residual + relu, and 1/2/3 threads.
#include <catch.hpp>

#include <cstring>
#include <vector>

#include "engine/arena.h"
#include "engine/kernels/conv2d.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/parallel.h"
#include "kernel_test_util.h"

using namespace p3d;
using testutil::rnd;

namespace {
struct Case {
    Conv2dGeom g;
    int n, h, w;
};
Conv2dGeom geom(int cin, int cout, int k, int s, int p, int d = 1, int groups = 1) {
    Conv2dGeom g;
    g.cin = cin, g.cout = cout, g.kh = g.kw = k, g.sh = g.sw = s, g.ph = g.pw = p, g.dh = g.dw = d, g.groups = groups;
    return g;
}
const Case kCases[] = {
    {geom(3, 15, 1, 1, 0), 1, 7, 9},      // 1x1, K odd (3 -> pair padding), N not a panel multiple
    {geom(64, 40, 1, 1, 0), 2, 16, 16},   // 1x1, batch 2, N = 256 (whole panels)
    {geom(33, 17, 1, 2, 0), 1, 13, 11},   // 1x1 stride 2 (im2col)
    {geom(3, 16, 7, 2, 3), 1, 30, 34},    // the ResNet stem shape, K = 147
    {geom(20, 30, 3, 2, 1), 1, 17, 15},   // strided 3x3
    {geom(100, 29, 3, 1, 1), 1, 9, 10},   // 3x3 stride 1, K = 900 (three K-blocks)
    {geom(8, 6, 3, 1, 2, 2, 2), 2, 11, 12},  // dilation 2, groups 2
    {geom(770, 15, 1, 1, 0), 1, 5, 7},    // 1x1, K = 770 (even blocks 386 + 384)
};
}  // namespace

TEST_CASE("bf16 conv equals conv2d_nchw_bf16_ref bit for bit", "[kernel][bf16][conv]") {
    set_num_threads(2);
    Arena arena;
    int ci = 0;
    for (const Case& c : kCases) {
        const Conv2dShape s{c.g, c.n, c.h, c.w};
        const int64_t wn = (int64_t)c.g.cout * (c.g.cin / c.g.groups) * c.g.kh * c.g.kw;
        const int64_t yn = (int64_t)c.n * c.g.cout * s.oh() * s.ow();
        auto x = rnd((size_t)c.n * c.g.cin * c.h * c.w, 31 + ci), w = rnd((size_t)wn, 41 + ci);
        auto bias = rnd((size_t)c.g.cout, 51 + ci), res = rnd((size_t)yn, 61 + ci);
        // Winograd off for the 3x3 stride-1 case, so it takes the bf16 direct path
        PackedConv pw = conv2d_pack(c.g, w.data(), KernelIsa::best, WinoMode::never, WinoWeights::none, 0, Precision::bf16);
        REQUIRE(pw.bf16);
        for (int mode = 0; mode < 3; ++mode) {  // 0: plain, 1: bias + relu, 2: bias + residual + relu
            const float* bp = mode ? bias.data() : nullptr;
            const float* rp = mode == 2 ? res.data() : nullptr;
            const Act act = mode ? Act::relu : Act::none;
            std::vector<float> ref((size_t)yn), y1;
            conv2d_nchw_bf16_ref(s, x.data(), w.data(), bp, rp, act, ref.data());
            for (int t : {1, 2, 3}) {
                set_num_threads(t);
                std::vector<float> y((size_t)yn, -7.f);
                conv2d_nchw_f32(s, x.data(), pw, bp, rp, act, y.data(), arena, false);
                INFO("case " << ci << " mode " << mode << " threads " << t);
                CHECK(std::memcmp(y.data(), ref.data(), y.size() * 4) == 0);
                if (t == 1) y1 = y;
                else CHECK(std::memcmp(y.data(), y1.data(), y.size() * 4) == 0);
            }
            set_num_threads(2);
        }
        ++ci;
    }
}

TEST_CASE("bf16 conv: Winograd convs keep fp32 panels, others take bf16", "[kernel][bf16][conv]") {
    auto w = rnd(64 * 64 * 9, 3);
    PackedConv wino = conv2d_pack(geom(64, 64, 3, 1, 1), w.data(), KernelIsa::best, WinoMode::auto_, WinoWeights::per_call,
                                  0, Precision::bf16);
    CHECK(wino.wino_ok);
    CHECK(!wino.bf16);
    PackedConv direct = conv2d_pack(geom(64, 64, 1, 1, 0), w.data(), KernelIsa::best, WinoMode::auto_,
                                    WinoWeights::per_call, 0, Precision::bf16);
    CHECK(direct.bf16);
    PackedConv small = conv2d_pack(geom(64, 2, 3, 1, 1), w.data(), KernelIsa::best, WinoMode::auto_,
                                   WinoWeights::per_call, 0, Precision::bf16);  // cout <= 8: small-cout path
    CHECK(!small.bf16);
    // dilated 3x3s: Winograd in fp32, the bf16 direct GEMM under bf16
    PackedConv dil32 = conv2d_pack(geom(64, 64, 3, 1, 2, 2), w.data(), KernelIsa::best, WinoMode::auto_,
                                   WinoWeights::per_call, 0, Precision::fp32);
    CHECK(dil32.wino_ok);
    PackedConv dil = conv2d_pack(geom(64, 64, 3, 1, 2, 2), w.data(), KernelIsa::best, WinoMode::auto_,
                                 WinoWeights::per_call, 0, Precision::bf16);
    CHECK(!dil.wino_ok);
    CHECK(dil.bf16);
}

TEST_CASE("conv2d_bf16_pays: 1x1s and wide kxk convs; not the stem or thin kxk convs", "[kernel][bf16][conv]") {
    CHECK(conv2d_bf16_pays(geom(64, 256, 1, 1, 0)));
    CHECK(conv2d_bf16_pays(geom(512, 18, 1, 1, 0)));
    CHECK(conv2d_bf16_pays(geom(64, 64, 3, 2, 1)));
    CHECK(conv2d_bf16_pays(geom(16, 32, 3, 2, 1)));
    CHECK_FALSE(conv2d_bf16_pays(geom(3, 64, 7, 2, 3)));   // the stems
    CHECK_FALSE(conv2d_bf16_pays(geom(6, 64, 7, 2, 3)));
    CHECK_FALSE(conv2d_bf16_pays(geom(512, 18, 3, 1, 1)));  // a DCN offset conv
    CHECK_FALSE(conv2d_bf16_pays(geom(15, 64, 3, 1, 1)));
    CHECK_FALSE(conv2d_bf16_pays(geom(64, 31, 3, 1, 1)));
    CHECK_FALSE(conv2d_bf16_pays(geom(64, 4, 1, 1, 0)));    // small cout
}
