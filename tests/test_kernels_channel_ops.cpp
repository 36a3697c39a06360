// Channel and selection kernels moved out of the model files (engine/kernels/channel_ops.h,
// engine/kernels/select.h): fast vs naive twin on awkward shapes, 1 and 2 threads, bit for bit
// (each output element is computed in the same operation order in both).
#include <catch.hpp>

#include <cstring>
#include <vector>

#include "engine/kernels/channel_ops.h"
#include "engine/kernels/select.h"
#include "engine/parallel.h"
#include "kernel_test_util.h"

using namespace p3d;
using testutil::rnd;

namespace {
bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}
}  // namespace

TEST_CASE("softmax_channels / se_gate equal their naive twins", "[kernel][channel]") {
    struct S {
        int64_t n, c, hw;
    };
    for (S s : {S{1, 1, 1}, S{1, 90, 5184}, S{2, 7, 63}, S{3, 5, 65}, S{1, 3, 129}}) {
        for (int th : {1, 2}) {
            set_num_threads(th);
            std::vector<float> x = rnd((size_t)(s.n * s.c * s.hw), 7);
            for (float& v : x) v *= 20.f;  // logits large enough that the max subtraction matters
            std::vector<float> a = x, b = x;
            softmax_channels_nchw_f32(a.data(), s.n, s.c, s.hw);
            softmax_channels_nchw_f32_ref(b.data(), s.n, s.c, s.hw);
            CHECK(same_bits(a, b));
            double colsum = 0;  // a softmax: every pixel's column sums to 1
            for (int64_t k = 0; k < s.c; ++k) colsum += a[(size_t)(k * s.hw)];
            CHECK(std::abs(colsum - 1.0) < 1e-5);
            std::vector<float> g = rnd((size_t)(s.n * s.c), 8), y1(x.size()), y2(x.size());
            se_gate_nchw_f32(x.data(), g.data(), s.n, s.c, s.hw, y1.data());
            se_gate_nchw_f32_ref(x.data(), g.data(), s.n, s.c, s.hw, y2.data());
            CHECK(same_bits(y1, y2));
        }
    }
    set_num_threads(2);
}

TEST_CASE("pixel_shuffle_into equals its naive twin, at a channel offset of a wider output", "[kernel][channel]") {
    struct S {
        int n, cout, s, h, w, ytotal, c0;
    };
    for (S s : {S{1, 3, 2, 5, 7, 8, 2}, S{2, 4, 4, 3, 3, 4, 0}, S{1, 1, 1, 1, 1, 1, 0}, S{1, 5, 8, 2, 3, 7, 1}}) {
        std::vector<float> t = rnd((size_t)s.n * s.cout * s.s * s.s * s.h * s.w, 3);
        const size_t ysz = (size_t)s.n * s.ytotal * s.h * s.s * s.w * s.s;
        std::vector<float> a(ysz, -7.f), b(ysz, -7.f);
        pixel_shuffle_into_nchw_f32(t.data(), s.n, s.cout, s.s, s.h, s.w, a.data(), s.ytotal, s.c0);
        pixel_shuffle_into_nchw_f32_ref(t.data(), s.n, s.cout, s.s, s.h, s.w, b.data(), s.ytotal, s.c0);
        CHECK(same_bits(a, b));
        // channels outside [c0, c0 + cout) are untouched
        const size_t plane = (size_t)s.h * s.s * s.w * s.s;
        if (s.c0 > 0) CHECK(a[0] == -7.f);
        CHECK(a[(size_t)s.c0 * plane] == t[0]);
    }
}

TEST_CASE("row_max / transpose equal their naive twins", "[kernel][select]") {
    for (int64_t rows : {1, 31, 33, 257, 600})
        for (int64_t cols : {1, 5, 32, 91}) {
            std::vector<float> x = rnd((size_t)(rows * cols), (uint32_t)(rows * 7 + cols));
            std::vector<float> m1((size_t)rows), m2((size_t)rows), t1(x.size()), t2(x.size());
            row_max_f32(rows, cols, x.data(), m1.data());
            row_max_f32_ref(rows, cols, x.data(), m2.data());
            CHECK(same_bits(m1, m2));
            transpose_f32(rows, cols, x.data(), t1.data());
            transpose_f32_ref(rows, cols, x.data(), t2.data());
            CHECK(same_bits(t1, t2));
            CHECK(t1[(size_t)((cols - 1) * rows)] == x[(size_t)(cols - 1)]);
        }
}
