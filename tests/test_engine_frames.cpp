// Engine-wide properties of the per-frame path on real layer stacks:
//  - after the first frame, a forward pass makes NO heap allocation (counted process-wide);
//  - outputs are bit-identical for 1, 2 and 3 threads.
#include <catch.hpp>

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
