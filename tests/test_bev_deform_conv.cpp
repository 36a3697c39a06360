// DCNv1 kernel: fast path (native Vec and scalar Vec) vs the naive twin on awkward shapes, with
// offsets that put sampling points on/beyond the border, and thread-count invariance.
#include <catch.hpp>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "engine/arena.h"
#include "engine/kernels/deform_conv2d.h"
#include "engine/parallel.h"

using namespace p3d;

namespace {

struct Case {
    DeformConv2dShape s;
    float off_scale;
};

std::vector<float> rnd(size_t n, std::mt19937& g, float scale) {
    std::normal_distribution<float> d(0.f, 1.f);
    std::vector<float> v(n);
    for (auto& x : v) x = d(g) * scale;
    return v;
}

double max_err(const std::vector<float>& a, const std::vector<float>& b) {
    double m = 0;
    for (size_t i = 0; i < a.size(); ++i) m = std::max(m, (double)std::fabs(a[i] - b[i]) / (1.0 + std::fabs(b[i])));
    return m;
}

DeformConv2dShape mk(int n, int cin, int cout, int h, int w, int groups, int k = 3, int stride = 1, int pad = 1,
                     int dil = 1) {
    DeformConv2dShape s;
    s.n = n, s.cin = cin, s.cout = cout, s.h = h, s.w = w, s.groups = groups;
    s.kh = s.kw = k, s.sh = s.sw = stride, s.ph = s.pw = pad, s.dh = s.dw = dil;
    return s;
}

}  // namespace

TEST_CASE("deform_conv2d fast == naive twin over shape sweep", "[kernel]") {
    const unsigned seed = 20261213;
    std::printf("deform_conv2d sweep seed %u\n", seed);
    std::mt19937 g(seed);
    std::vector<Case> cases = {
        {mk(1, 8, 8, 5, 7, 4), 1.5f},      // groups 4 as in HeightNet
        {mk(2, 12, 20, 9, 11, 4), 3.f},    // batch 2, channels not multiple of 16, big offsets (outside)
        {mk(1, 5, 3, 1, 1, 1), 0.7f},      // 1-pixel map
        {mk(1, 6, 9, 3, 13, 3), 0.3f},     // groups 3
        {mk(1, 4, 6, 10, 9, 2, 3, 2, 1), 2.f},    // stride 2
        {mk(1, 4, 4, 11, 10, 1, 3, 1, 2, 2), 2.f},  // dilation 2, pad 2
        {mk(1, 3, 5, 6, 6, 1, 1, 1, 0), 1.f},       // 1x1 kernel
        {mk(1, 16, 34, 7, 8, 2, 3, 1, 0), 0.f},     // no padding, zero offsets (plain conv), rows % 6 != 0
        {mk(1, 7, 7, 6, 40, 7), 5.f},               // depthwise-like groups, pixels > one tile
    };
    for (const Case& c : cases) {
        const DeformConv2dShape& s = c.s;
        const int KK = s.kh * s.kw;
        auto x = rnd((size_t)s.n * s.cin * s.h * s.w, g, 1.f);
        auto off = rnd((size_t)s.n * 2 * KK * s.oh() * s.ow(), g, c.off_scale);
        // integral offsets hit the exact-border and integer-coordinate branches
        for (size_t i = 0; i < off.size(); i += 5) off[i] = std::round(off[i]);
        auto w = rnd((size_t)s.cout * (s.cin / s.groups) * KK, g, 0.5f);
        const size_t ny = (size_t)s.n * s.cout * s.oh() * s.ow();
        std::vector<float> ref(ny), fast(ny, -7.f), scal(ny, -7.f);
        Arena arena;
        deform_conv2d_nchw_f32_ref(s, x.data(), off.data(), w.data(), ref.data());
        deform_conv2d_nchw_f32(s, x.data(), off.data(), w.data(), fast.data(), arena);
        deform_conv2d_nchw_f32_scalar(s, x.data(), off.data(), w.data(), scal.data(), arena);
        INFO("n " << s.n << " cin " << s.cin << " cout " << s.cout << " h " << s.h << " w " << s.w << " groups "
                  << s.groups << " k " << s.kh << " stride " << s.sh << " dil " << s.dh);
        CHECK(max_err(fast, ref) < 1e-5);
        CHECK(max_err(scal, ref) < 1e-5);
    }
}

TEST_CASE("deform_conv2d bilinear border rule", "[kernel]") {
    // 1 channel 2x3 map, 1x1 kernel: y = bilerp0(x, h + dy, w + dx); check hand values.
    DeformConv2dShape s = mk(1, 1, 1, 2, 3, 1, 1, 1, 0);
    std::vector<float> x = {1, 2, 3, 4, 5, 6}, w = {1.f};
    auto run = [&](float dy, float dx) {
        std::vector<float> off(2 * 6), y(6), yr(6);
        for (int p = 0; p < 6; ++p) off[p] = dy, off[6 + p] = dx;
        Arena a;
        deform_conv2d_nchw_f32(s, x.data(), off.data(), w.data(), y.data(), a);
        deform_conv2d_nchw_f32_ref(s, x.data(), off.data(), w.data(), yr.data());
        for (int p = 0; p < 6; ++p) REQUIRE(y[p] == Approx(yr[p]).margin(1e-6));
        return y;
    };
    auto y = run(0.5f, 0.25f);
    CHECK(y[0] == Approx(0.5 * (0.75 * 1 + 0.25 * 2) + 0.5 * (0.75 * 4 + 0.25 * 5)));
    CHECK(y[2] == Approx(0.5 * 0.75 * 3 + 0.5 * 0.75 * 6));  // right neighbours outside -> 0
    CHECK(y[3] == Approx(0.5 * (0.75 * 4 + 0.25 * 5)));      // bottom neighbours outside
    y = run(-1.f, 0.f);  // y = -1 exactly for row 0: outside (value 0); row 1 reads row 0
    CHECK(y[0] == 0.f);
    CHECK(y[3] == Approx(1.f));
    y = run(-0.5f, 0.f);  // y = -0.5: half of row 0
    CHECK(y[1] == Approx(1.f));
    y = run(0.f, 3.f);  // x >= W for every pixel
    for (float v : y) CHECK(v == 0.f);
}

TEST_CASE("deform_conv2d is bit-identical for 1, 2, 3 threads", "[kernel]") {
    std::mt19937 g(7);
    DeformConv2dShape s = mk(2, 16, 24, 9, 19, 4);
    auto x = rnd((size_t)s.n * s.cin * s.h * s.w, g, 1.f);
    auto off = rnd((size_t)s.n * 18 * s.oh() * s.ow(), g, 2.f);
    auto w = rnd((size_t)s.cout * 4 * 9, g, 0.5f);
    std::vector<std::vector<float>> ys;
    const int saved = num_threads();
    for (int t : {1, 2, 3}) {
        set_num_threads(t);
        std::vector<float> y((size_t)s.n * s.cout * s.oh() * s.ow());
        Arena a;
        deform_conv2d_nchw_f32(s, x.data(), off.data(), w.data(), y.data(), a);
        ys.push_back(y);
    }
    set_num_threads(saved);
    CHECK(ys[0] == ys[1]);
    CHECK(ys[0] == ys[2]);
}
