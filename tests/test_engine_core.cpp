// Engine core: Tensor views, the pooled Arena, the SIMD wrapper on every ISA this build has.
#include <catch.hpp>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "engine/arena.h"
#include "engine/cache_info.h"
#include "engine/parallel.h"
#include "engine/simd.h"
#include "engine/tensor.h"

using namespace p3d;

TEST_CASE("tensor views share storage and check their bounds", "[engine]") {
    Tensor t = Tensor::empty({2, 3, 4});
    CHECK(reinterpret_cast<uintptr_t>(t.data()) % 64 == 0);
    for (int i = 0; i < 24; ++i) t.data()[i] = (float)i;
    Tensor r = t.reshape({6, 4});
    CHECK(r.data() == t.data());
    Tensor s = t.index0(1);
    CHECK(s.shape() == Shape{3, 4});
    CHECK(s.data()[0] == 12.f);
    Tensor sl = r.slice0(2, 5);
    CHECK(sl.shape() == Shape{3, 4});
    CHECK(sl.data()[0] == 8.f);
    CHECK_THROWS_AS(t.reshape({5, 5}), ShapeError);
    CHECK_THROWS_AS(r.slice0(4, 7), ShapeError);
    CHECK_THROWS_AS(Shape({1, 2, 3, 4, 5, 6, 7}), ShapeError);
    Tensor c = t.clone();
    c.data()[0] = 100.f;
    CHECK(t.data()[0] == 0.f);
    // A view keeps the storage alive after the original handle dies.
    Tensor keep;
    {
        Tensor tmp = Tensor::zeros({5});
        tmp.data()[4] = 7.f;
        keep = tmp.reshape({1, 5});
    }
    CHECK(keep.data()[4] == 7.f);
}

TEST_CASE("arena reuses a range once its last tensor dies", "[engine]") {
    Arena a;
    float* p1;
    {
        Tensor x = a.alloc({1000});
        p1 = x.data();
        CHECK(reinterpret_cast<uintptr_t>(p1) % 64 == 0);
        Tensor view = x.reshape({10, 100});
        x = Tensor();
        // still held by the view: a new request of the same class must get another block
        Tensor y = a.alloc({1000});
        CHECK(y.data() != p1);
        CHECK(a.blocks_created() == 2);
    }
    CHECK(a.bytes_in_use() == 0);
    Tensor z = a.alloc({990});  // fits the freed ranges
    CHECK(a.blocks_created() == 2);
    CHECK((z.data() == p1 || a.peak_in_use() > 0));
    Tensor big = a.alloc({1 << 20});
    CHECK(a.blocks_created() == 3);
    Tensor zz = a.zeros({17});
    for (int i = 0; i < 17; ++i) CHECK(zz.data()[i] == 0.f);
}

TEST_CASE("arena: freed neighbours coalesce, so a larger request reuses them", "[engine]") {
    Arena a;
    {
        Tensor x = a.alloc({1000}), y = a.alloc({1000}), z = a.alloc({1000});
        CHECK(a.blocks_created() == 3);
        x = Tensor();
        y = Tensor();  // x and y's ranges merge into one
        Tensor w = a.alloc({2000});
        CHECK(a.blocks_created() == 3);  // no growth: served from the merged range
        CHECK(a.bytes_reserved() == 3 * 4096);
    }
    CHECK(a.bytes_in_use() == 0);
    // A chain of shrinking tensors: the pool stays at the two largest live at once.
    for (int i = 10; i > 0; --i) {
        Tensor p = a.alloc({1000 * i}), q = a.alloc({1000 * i});
    }
    CHECK(a.bytes_reserved() == 2 * 40192);  // 10000 floats = 40000 B, rounded to 256 B
}

TEST_CASE("arena: a repeated frame creates no new blocks", "[engine]") {
    Arena a;
    auto frame = [&] {
        Tensor x = a.alloc({64, 64});
        for (int i = 0; i < 10; ++i) {
            Tensor y = a.alloc({64, 64 + i});
            Tensor z = a.alloc({32});
            x = y;  // old x dies here, like a layer chain
        }
    };
    frame();
    size_t blocks = a.blocks_created(), reserved = a.bytes_reserved();
    for (int k = 0; k < 3; ++k) frame();
    CHECK(a.blocks_created() == blocks);
    CHECK(a.bytes_reserved() == reserved);
}

template <class V>
static void check_vec_ops() {
    const int W = V::W;
    std::vector<float> a(W), b(W), c(W), out(W + 1, -1.f);
    for (int i = 0; i < W; ++i) {
        a[i] = 0.5f * i - 1.f;
        b[i] = 2.f - 0.25f * i;
        c[i] = (float)(i % 3);
    }
    V va = V::load(a.data()), vb = V::load(b.data()), vc = V::load(c.data());
    fma(va, vb, vc).store(out.data());
    for (int i = 0; i < W; ++i) CHECK(out[i] == std::fma(a[i], b[i], c[i]));
    max(va, vb).store(out.data());
    for (int i = 0; i < W; ++i) CHECK(out[i] == std::max(a[i], b[i]));
    min(va, vb).store(out.data());
    for (int i = 0; i < W; ++i) CHECK(out[i] == std::min(a[i], b[i]));
    (va - vb).store(out.data());
    for (int i = 0; i < W; ++i) CHECK(out[i] == a[i] - b[i]);
    (va * vb + vc).store(out.data());
    for (int i = 0; i < W; ++i) CHECK(out[i] == a[i] * b[i] + c[i]);
    float s = 0;
    for (int i = 0; i < W; ++i) s += c[i];
    CHECK(vc.hsum() == s);  // small integers: exact in any order
    for (int n = 0; n <= W; ++n) {
        std::vector<float> dst(W + 1, 42.f);
        V p = V::load_n(a.data(), n);
        p.store_n(dst.data(), n);
        for (int i = 0; i < W + 1; ++i) CHECK(dst[i] == (i < n ? a[i] : 42.f));
        V::set1(3.f).store(out.data());
        CHECK(out[W - 1] == 3.f);
    }
    V::zero().store(out.data());
    CHECK(out[0] == 0.f);
}

TEST_CASE("simd wrapper: scalar path (always built)", "[engine][simd]") { check_vec_ops<simd::VecScalar>(); }
#ifdef P3D_HAVE_VEC256
TEST_CASE("simd wrapper: AVX2", "[engine][simd]") { check_vec_ops<simd::Vec256>(); }
#endif
#ifdef P3D_HAVE_VEC512
TEST_CASE("simd wrapper: AVX-512", "[engine][simd]") { check_vec_ops<simd::Vec512>(); }
#endif
#ifdef P3D_HAVE_VECNEON
TEST_CASE("simd wrapper: NEON", "[engine][simd]") {
    check_vec_ops<simd::VecNeon>();
    // max / min pick the second operand when either is NaN, as VecScalar (and x86 maxps) do
    const float nan = std::nanf("");
    const float a[4] = {nan, 1.f, 2.f, nan}, b[4] = {0.f, nan, 3.f, nan};
    float mx[4], mn[4];
    max(simd::VecNeon::load(a), simd::VecNeon::load(b)).store(mx);
    min(simd::VecNeon::load(a), simd::VecNeon::load(b)).store(mn);
    for (int i = 0; i < 4; ++i) {
        const float sx = max(simd::VecScalar{a[i]}, simd::VecScalar{b[i]}).v, sn = min(simd::VecScalar{a[i]}, simd::VecScalar{b[i]}).v;
        CHECK(std::memcmp(&mx[i], &sx, 4) == 0);
        CHECK(std::memcmp(&mn[i], &sn, 4) == 0);
    }
    uint16_t h[4] = {0x3c00, 0xc000, 0x7bff, 0x0001};
    float f[4];
    simd::VecNeon::load_h(h).store(f);
    for (int i = 0; i < 4; ++i) CHECK(f[i] == simd::half_to_float(h[i]));
}
#endif

TEST_CASE("set_num_threads makes every worker flush denormals to zero", "[engine][threads]") {
    for (int t : {2, 3, 1}) {
        set_num_threads(t);
        std::vector<float> out(64, -1.f);
        volatile float a = 1e-30f, b = 1e-10f;  // a * b = 1e-40: a denormal
        parallel_for(64, [&](int64_t i) { out[i] = a * b; });
        for (float v : out) CHECK(v == 0.f);
        volatile float d = 1e-40f;  // a denormal input reads as zero too
        CHECK(d * 1e30f == 0.f);
    }
    set_num_threads(2);
}

TEST_CASE("cache sizes: sysfs strings parse; the engine reads an L2 at run time", "[engine][cache]") {
    using p3d::parse_cache_size;
    REQUIRE(parse_cache_size("48K") == 48 * 1024);
    REQUIRE(parse_cache_size("1024K\n") == 1 << 20);
    REQUIRE(parse_cache_size("32M") == 32 << 20);
    REQUIRE(parse_cache_size("512") == 512);
    REQUIRE(parse_cache_size("") == 0);
    REQUIRE(parse_cache_size("K") == 0);
    REQUIRE(parse_cache_size("12Q") == 0);
    REQUIRE(parse_cache_size("99999999999999999K") == 0);
    REQUIRE(parse_cache_size(nullptr) == 0);
    const p3d::CacheInfo& c = p3d::cache_info();
    INFO("source " << c.source << " L1d " << c.l1d << " L2 " << c.l2 << " L3 " << c.l3);
    REQUIRE(c.l2 > 0);
    REQUIRE(std::string(c.source).size() > 0);
    REQUIRE(&c == &p3d::cache_info());
}
