// Engine-wide properties of the per-frame path on real layer stacks:
//  - after the first frame, a forward pass makes NO heap allocation (counted process-wide);
//  - outputs are bit-identical for 1, 2 and 3 threads.
#include <catch.hpp>

#include <cmath>
#include <cstring>

#include "alloc_counter.h"
#include "engine/parallel.h"
#include "model_fixtures.h"

using namespace p3d;
using namespace p3d::testing;

static Tensor input(Ctx& ctx, int n, int h, int w, uint32_t seed) {
    Tensor x = ctx.arena.alloc({n, 3, h, w});
    auto v = random_floats((size_t)x.numel(), seed, 1.f);
    std::memcpy(x.data(), v.data(), v.size() * 4);
    return x;
}

TEST_CASE("conv stack: no heap allocation after the first frame", "[engine][alloc]") {
    ConvStack m;
    m.build(temp_path("convstack_alloc.st"));
    Ctx ctx;
    set_num_threads(2);
    Tensor x = input(ctx, 2, 37, 45, 11);
    float checksum = 0;
    auto frame = [&] {
        Tensor y = m.forward(x, ctx);
        checksum += y.data()[0];
    };
    frame();  // first frame: the arena grows
    long n = count_allocations([&] {
        frame();
        frame();
    });
    CHECK(n == 0);
    // The counter itself works (the test could not pass with a dead counter).
    static int* volatile sink;
    long m2 = count_allocations([] {
        sink = new int(3);
        delete sink;
    });
    CHECK(m2 >= 1);
}

TEST_CASE("conv stack: bit-identical output for 1, 2 and 3 threads", "[engine][threads]") {
    ConvStack m;
    m.build(temp_path("convstack_thr.st"));
    Ctx ctx;
    Tensor x = input(ctx, 2, 41, 29, 12);
    std::vector<float> ref;
    for (int t : {1, 2, 3}) {
        set_num_threads(t);
        Tensor y = m.forward(x, ctx);
        std::vector<float> v(y.data(), y.data() + y.numel());
        if (ref.empty())
            ref = v;
        else
            CHECK(std::memcmp(ref.data(), v.data(), v.size() * 4) == 0);
    }
}

// The same two properties on a whole ResNet-101 (full depth, reduced width) loaded from its
// bundled golden, which also pins the result to the reference.
#include "layers/resnet.h"

TEST_CASE("ResNet-101: no allocation after frame 1, bit-identical across threads, matches golden",
          "[engine][alloc][threads]") {
    TensorFile f = TensorFile::open("tests/golden/layers_resnet101_w4.safetensors");
    WeightStore ws(f);
    ResNetConfig cfg;
    cfg.depth = 101;
    cfg.base_width = 4;
    ResNet net;
    net.load(ws, "", cfg);
    ws.check_all_used();
    Tensor x = f.read_f32(*f.find("in/x"));
    Ctx ctx;
    set_num_threads(2);
    std::array<Tensor, 4> out;
    auto frame = [&] { out = net.forward(x, ctx); };
    frame();
    out = {};
    long n = count_allocations([&] {
        frame();
        out = {};
        frame();
    });
    CHECK(n == 0);
    Tensor c5 = f.read_f32(*f.find("out/c5"));
    REQUIRE(out[3].shape() == c5.shape());
    for (int64_t i = 0; i < c5.numel(); ++i) REQUIRE(std::fabs(out[3].data()[i] - c5.data()[i]) <= 2e-4f + 2e-4f * std::fabs(c5.data()[i]));
    std::vector<float> ref(out[3].data(), out[3].data() + out[3].numel());
    for (int t : {1, 3}) {
        set_num_threads(t);
        out = net.forward(x, ctx);
        CHECK(std::memcmp(ref.data(), out[3].data(), ref.size() * 4) == 0);
        std::vector<float> c2(out[0].data(), out[0].data() + out[0].numel());
        set_num_threads(2);
        out = net.forward(x, ctx);
        CHECK(std::memcmp(c2.data(), out[0].data(), c2.size() * 4) == 0);
    }
}
