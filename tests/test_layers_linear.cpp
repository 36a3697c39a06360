// Linear: loads nn.Linear names/shapes from a weights file and matches a naive double-precision
// x W^T + b over awkward sizes, leading dims, with/without bias and with ReLU; fp16fma (armv8.2)
// equals the scalar fp16 twin, and is refused on other builds.
#include <cstring>
#include <vector>

#include "alloc_counter.h"
#include "engine/check.h"
#include "engine/kernels/gemm_f16_neon.h"
#include "engine/parallel.h"
#include "layers/linear.h"
#include "layers/precision.h"
#include "test_layers_util.h"
#include "test_shapes.h"

using namespace p3d;

static std::vector<float> naive_linear(const Tensor& x, const Tensor& w, const float* b, int64_t in, int64_t out, bool relu) {
    int64_t m = x.numel() / in;
    std::vector<float> y((size_t)(m * out));
    for (int64_t r = 0; r < m; ++r)
        for (int64_t o = 0; o < out; ++o) {
            double s = b ? b[o] : 0.0;
            for (int64_t k = 0; k < in; ++k) s += (double)x.data()[r * in + k] * w.data()[o * in + k];
            y[r * out + o] = relu && s < 0 ? 0.f : (float)s;
        }
    return y;
}

TEST_CASE("Linear matches x W^T + b", "[layer]") {
    struct Case { Shape x; int64_t in, out; bool bias, relu; };
    std::vector<Case> cases = {
        {{1, 7}, 7, 5, true, false},   {{3, 4, 17}, 17, 33, false, false}, {{2, 256}, 256, 91, true, true},
        {{1}, 1, 1, true, false},      {{5, 1, 1, 3}, 3, 16, true, true},  {{0, 8}, 8, 4, true, false},
    };
    uint32_t seed = 1;
    for (const Case& c : cases) {
        Tensor w = test::rand_tensor({c.out, c.in}, seed++), b = test::rand_tensor({c.out}, seed++);
        Tensor x = test::rand_tensor(c.x, seed++);
        std::string path = test::temp_path("linear");
        TensorWriter tw;
        tw.add("fc.weight", w);
        if (c.bias) tw.add("fc.bias", b);
        tw.save(path);
        TensorFile f = TensorFile::open(path);
        WeightStore ws(f);
        Linear lin;
        lin.load(ws, "fc", c.in, c.out, c.bias, c.relu ? Act::relu : Act::none);
        ws.check_all_used();
        Ctx ctx;
        Tensor y = lin.forward(x, ctx);
        std::remove(path.c_str());
        Shape es = c.x;
        es.d[es.nd - 1] = c.out;
        REQUIRE(y.shape() == es);
        std::vector<float> e = naive_linear(x, w, c.bias ? b.data() : nullptr, c.in, c.out, c.relu);
        CHECK(test::all_close(y.data(), e.data(), y.numel(), 1e-5, 1e-5, "linear"));
    }
}

TEST_CASE("Linear rejects wrong weight shapes and inputs", "[layer]") {
    std::string path = test::temp_path("linear_bad");
    TensorWriter tw;
    tw.add("fc.weight", test::rand_tensor({4, 3}, 9));
    tw.save(path);
    TensorFile f = TensorFile::open(path);
    WeightStore ws(f);
    Linear lin;
    // Transposed expectation: [out=3, in=4] is not in the file ([4, 3]).
    CHECK_THROWS_AS(lin.load(ws, "fc", 4, 3, false), InputError);
    // Missing bias.
    CHECK_THROWS_AS(lin.load(ws, "fc", 3, 4, true), InputError);
    lin.load(ws, "fc", 3, 4, false);
    Ctx ctx;
    CHECK_THROWS_AS(lin.forward(Tensor::zeros({2, 4}), ctx), ShapeError);
    std::remove(path.c_str());
}

// The fused FFN (row blocks, hidden rows in thread scratch) must give exactly the two-GEMM result,
// for any thread count, with and without the padded hidden stride, and allocate nothing per call.
TEST_CASE("feed_forward equals down(up(x)) bit for bit, any thread count, no per-call heap", "[layer]") {
    struct Case { int64_t rows, in, hidden, out; };
    const Case cases[] = {{2000, 40, 2048, 24}, {2711, 33, 300, 17}, {100, 8, 64, 8}};  // last: unfused
    uint32_t seed = 100;
    for (Case c : cases) {
        if (testutil::reduced_shapes() && c.rows > 1000) c.rows /= 4;  // still several row blocks
        Tensor w1 = test::rand_tensor({c.hidden, c.in}, seed++), b1 = test::rand_tensor({c.hidden}, seed++);
        Tensor w2 = test::rand_tensor({c.out, c.hidden}, seed++), b2 = test::rand_tensor({c.out}, seed++);
        Tensor x = test::rand_tensor({1, c.rows, c.in}, seed++);
        Linear up, down;
        up.load_raw(w1.data(), b1.data(), c.in, c.hidden, Act::relu);
        down.load_raw(w2.data(), b2.data(), c.hidden, c.out);
        std::vector<float> first;
        for (int t : {1, 2, 3}) {
            set_num_threads(t);
            Ctx ctx;
            Tensor ref = down.forward(up.forward(x, ctx), ctx);
            Tensor y = feed_forward(up, down, x, ctx);
            REQUIRE(y.shape() == ref.shape());
            INFO("rows " << c.rows << " hidden " << c.hidden << " threads " << t);
            CHECK(std::memcmp(y.data(), ref.data(), (size_t)y.numel() * 4) == 0);
            if (t == 1) first.assign(y.data(), y.data() + y.numel());
            else CHECK(std::memcmp(y.data(), first.data(), first.size() * 4) == 0);
            feed_forward(up, down, x, ctx);
            long n = count_allocations([&] { feed_forward(up, down, x, ctx); });
            CHECK(n == 0);
        }
    }
    set_num_threads(2);
}

// Precision::fp16fma (armv8.2 builds): every Linear runs gemm_f16_packed on gemm_pack_b_h panels,
// so it equals the scalar fp16 twin bit for bit, and the fused FFN equals its two-GEMM form for
// any thread count, without per-call heap. Elsewhere load refuses it with UnsupportedError.
TEST_CASE("Linear in fp16fma: the fp16 FMA GEMM where built, refused elsewhere", "[layer][f16]") {
    const int64_t M = 37, in = 75, out = 51;
    Tensor x = test::rand_tensor({M, in}, 41), w = test::rand_tensor({out, in}, 42), b = test::rand_tensor({out}, 43);
#ifdef P3D_HAVE_GEMM_F16
    CHECK_NOTHROW(check_precision(Precision::fp16fma));
    Linear l;
    l.load_raw(w.data(), b.data(), in, out, Act::relu, Precision::fp16fma);
    CHECK(l.wh.N == out);
    PackedBH wh = gemm_pack_b_h(in, out, w.data(), in, /*trans_b=*/true);
    std::vector<float> ref((size_t)(M * out));
    gemm_f16_packed_plain(M, x.data(), in, wh, b.data(), Act::relu, ref.data(), out);
    Ctx ctx;
    Tensor y = l.forward(x, ctx);
    CHECK(std::memcmp(y.data(), ref.data(), ref.size() * 4) == 0);
    // and it is not the fp32 result (the option takes effect)
    Linear f;
    f.load_raw(w.data(), b.data(), in, out, Act::relu, Precision::fp32);
    Tensor yf = f.forward(x, ctx);
    CHECK(std::memcmp(y.data(), yf.data(), ref.size() * 4) != 0);

    const int64_t rows = testutil::reduced_shapes() ? 8 * 112 * 3 + 13 : 8 * 112 * 6 + 13, d = 40, hid = 300;
    Tensor xs = test::rand_tensor({rows, d}, 44), w1 = test::rand_tensor({hid, d}, 45), b1 = test::rand_tensor({hid}, 46);
    Tensor w2 = test::rand_tensor({d, hid}, 47), b2 = test::rand_tensor({d}, 48);
    Linear up, down;
    up.load_raw(w1.data(), b1.data(), d, hid, Act::relu, Precision::fp16fma);
    down.load_raw(w2.data(), b2.data(), hid, d, Act::none, Precision::fp16fma);
    std::vector<float> first, hbuf((size_t)(rows * hid));
    for (int t : {1, 2, 3}) {
        set_num_threads(t);
        Ctx c2;
        Tensor plain = down.forward(up.forward(xs, c2), c2);
        Tensor fused = feed_forward(up, down, xs, c2);
        INFO("threads " << t);
        CHECK(std::memcmp(fused.data(), plain.data(), (size_t)fused.numel() * 4) == 0);
        if (t == 1) first.assign(fused.data(), fused.data() + fused.numel());
        else CHECK(std::memcmp(fused.data(), first.data(), first.size() * 4) == 0);
        feed_forward(up, down, xs, c2);  // as above: the arena's bookkeeping has grown by now
        long n = count_allocations([&] { feed_forward(up, down, xs, c2); });
        CHECK(n == 0);
        n = count_allocations([&] { up.forward_rows(rows, xs.data(), d, hbuf.data(), hid); });  // no arena
        CHECK(n == 0);
    }
    set_num_threads(2);
#else
    CHECK_THROWS_AS(check_precision(Precision::fp16fma), UnsupportedError);
    Linear l;
    try {
        l.load_raw(w.data(), b.data(), in, out, Act::none, Precision::fp16fma);
        FAIL("fp16fma loaded on a build without P3D_HAVE_GEMM_F16");
    } catch (const UnsupportedError& e) {
        const std::string m = e.what();
        CHECK(m.find("precision fp16fma needs fp16 vector arithmetic") != std::string::npos);
        CHECK(m.find('\n') == std::string::npos);
    }
#endif
}
