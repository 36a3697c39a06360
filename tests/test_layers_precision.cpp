// Precision at the layer level (layers/precision.h): Linear in bf16 equals the bf16 GEMM twin,
// in fp16 equals fp32 arithmetic on the fp16-rounded weights; feed_forward in bf16 equals its
// unfused form; check_precision refuses bf16 only where the kernels cannot run it.
#include <catch.hpp>

#include <cstring>
#include <vector>

#include "engine/check.h"
#include "engine/ctx.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/parallel.h"
#include "kernel_test_util.h"
#include "layers/linear.h"
#include "layers/precision.h"

using namespace p3d;
using testutil::rnd;

TEST_CASE("Linear in bf16 and fp16 equals its twin", "[layer][bf16]") {
    set_num_threads(2);
    const int64_t M = 37, in = 75, out = 51;
    auto x = rnd(M * in, 1), w = rnd(out * in, 2), b = rnd(out, 3);
    Ctx ctx;
    Tensor xt = Tensor::view(x.data(), {M, in});
    {
        Linear l;
        l.load_raw(w.data(), b.data(), in, out, Act::relu, Precision::fp16);
        std::vector<float> wr(w.size()), ref(M * out);
        for (size_t i = 0; i < w.size(); ++i) wr[i] = gemm_round_f16(w[i]);
        Linear r;
        r.load_raw(wr.data(), b.data(), in, out, Act::relu, Precision::fp32);
        Tensor y = l.forward(xt, ctx), yr = r.forward(xt, ctx);
        CHECK(std::memcmp(y.data(), yr.data(), y.numel() * 4) == 0);
    }
    if (!gemm_bf16_available()) {
        Linear l;
        CHECK_THROWS_AS(l.load_raw(w.data(), b.data(), in, out, Act::none, Precision::bf16), UnsupportedError);
        return;
    }
    Linear l;
    l.load_raw(w.data(), b.data(), in, out, Act::relu, Precision::bf16);
    CHECK(l.w.bf16);
    std::vector<float> ref(M * out);
    gemm_bf16_ref(M, out, in, x.data(), in, w.data(), in, true, b.data(), Act::relu, ref.data(), out);
    Tensor y = l.forward(xt, ctx);
    CHECK(std::memcmp(y.data(), ref.data(), ref.size() * 4) == 0);
}

TEST_CASE("feed_forward in bf16 equals down(up(x)) bit for bit", "[layer][bf16]") {
    if (!gemm_bf16_available()) return;
    // (d, hidden): the fused bf16 block (ffn_bf16_rows) with odd d (pair padding), a hidden width
    // off the 32-column panels, down in several K-blocks (DINO's 256 -> 2048 -> 256); d = 800 does
    // not fit (up in two K-blocks) and runs the unfused pair. Rows leave a partial block and panel.
    struct Case {
        int64_t d, hid;
        bool fused;
    };
    for (const Case c : {Case{40, 96, true}, Case{41, 100, true}, Case{256, 2048, true}, Case{33, 1030, true},
                         Case{800, 64, false}}) {
        const int64_t rows = 8 * 112 * 2 + 13, d = c.d, hid = c.hid;  // enough rows for the fused path
        auto x = rnd(rows * d, 5), w1 = rnd(hid * d, 6), b1 = rnd(hid, 7), w2 = rnd(d * hid, 8), b2 = rnd(d, 9);
        Linear up, down;
        up.load_raw(w1.data(), b1.data(), d, hid, Act::relu, Precision::bf16);
        down.load_raw(w2.data(), b2.data(), hid, d, Act::none, Precision::bf16);
        INFO("d " << d << " hidden " << hid);
        CHECK(ffn_bf16_fits(up.w, down.w) == c.fused);
        Tensor xt = Tensor::view(x.data(), {rows, d});
        Ctx ctx;
        Tensor plain = down.forward(up.forward(xt, ctx), ctx);
        for (int nt : {1, 2, 3}) {
            set_num_threads(nt);
            Ctx c2;
            Tensor fused = feed_forward(up, down, xt, c2);
            INFO("threads " << nt);
            CHECK(std::memcmp(fused.data(), plain.data(), fused.numel() * 4) == 0);
        }
        set_num_threads(2);
    }
}

TEST_CASE("Conv2d in bf16: the stem and thin kxk convs keep fp32 (conv_precision)", "[layer][bf16]") {
    auto geom = [](int cin, int cout, int k, int s) {
        Conv2dGeom g;
        g.cin = cin, g.cout = cout, g.kh = g.kw = k, g.sh = g.sw = s, g.ph = g.pw = k / 2;
        return g;
    };
    CHECK(conv_precision(Precision::bf16, geom(6, 64, 7, 2)) == Precision::fp32);
    CHECK(conv_precision(Precision::bf16, geom(512, 18, 3, 1)) == Precision::fp32);
    CHECK(conv_precision(Precision::bf16, geom(128, 128, 3, 2)) == Precision::bf16);
    CHECK(conv_precision(Precision::bf16, geom(1024, 256, 1, 1)) == Precision::bf16);
    CHECK(conv_precision(Precision::fp16, geom(1024, 256, 1, 1)) == Precision::fp32);
    CHECK(conv_precision(Precision::fp32, geom(128, 128, 3, 2)) == Precision::fp32);
}

TEST_CASE("check_precision: fp32 and fp16 run everywhere, bf16 where gemm_bf16_available", "[layer][bf16]") {
    CHECK_NOTHROW(check_precision(Precision::fp32));
    CHECK_NOTHROW(check_precision(Precision::fp16));
    if (gemm_bf16_available())
        CHECK_NOTHROW(check_precision(Precision::bf16));
    else
        CHECK_THROWS_AS(check_precision(Precision::bf16), UnsupportedError);
}
