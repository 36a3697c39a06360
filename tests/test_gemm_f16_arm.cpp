// The fp16 FMA GEMM (engine/kernels/gemm_f16_neon.h, armv8.2 builds only; docs/arm.md "fp16 FMA"):
//  - the NEON kernel equals its scalar fp16 twin bit for bit (memcmp), for several chunk lengths,
//    tails in M, N and K, k-blocks, bias / ReLU and padded strides; and 1, 2, 3 threads agree;
//  - its error against the fp32 GEMM, per chunk length, for two inputs (printed: docs/arm.md's
//    table), bounded for the default chunk;
//  - the edges: K = 0 gives act(bias), an activation beyond the fp16 range gives inf;
//  - the conv variant (conv2d_f16_neon.h: weights on the left, im2col panels rounded to fp16)
//    equals its scalar twin bit for bit over 1x1 / strided / padded / dilated / grouped / stem-like
//    geometries, K across k-blocks, batch, bias / residual / ReLU, and 1, 2, 3 threads; its error
//    against the fp32 conv is bounded;
//  - a build without FP16 vector arithmetic (armv8, x86-64) has no such function.
#include <catch.hpp>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <vector>

#include "engine/arena.h"
#include "engine/kernels/conv2d_f16_neon.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/gemm_f16_neon.h"
#include "engine/parallel.h"
#include "kernel_test_util.h"

using namespace p3d;

#if !defined(P3D_HAVE_GEMM_F16)
TEST_CASE("fp16 FMA GEMM: absent where the target has no FP16 vector arithmetic", "[kernel][f16]") {
#if defined(__ARM_FEATURE_FP16_VECTOR_ARITHMETIC)
    FAIL("FEAT_FP16 target but P3D_HAVE_GEMM_F16 undefined");
#endif
    SUCCEED("gemm_f16_packed is not declared in this build");
}
#else

namespace {

struct D {
    int64_t m, n, k;
};
// Tails in every dimension; 513 and 1100 cross the 512-deep k-block.
const D kDims[] = {{1, 1, 1}, {9, 13, 7}, {8, 8, 16}, {17, 30, 100}, {37, 100, 513}, {16, 40, 1100}, {64, 256, 1024}};

// max |a - b| / max |b|
double rel_to_max(const std::vector<float>& a, const std::vector<float>& b) {
    double e = 0, s = 1e-30;
    for (size_t i = 0; i < a.size(); ++i) {
        e = std::max(e, (double)std::fabs(a[i] - b[i]));
        s = std::max(s, (double)std::fabs(b[i]));
    }
    return e / s;
}

float round_a(float a) { return (float)(__fp16)a; }  // FCVT: the kernel's activation rounding

}  // namespace

TEST_CASE("fp16 FMA GEMM equals its scalar fp16 twin bit for bit", "[kernel][f16]") {
    set_num_threads(2);
    const int chunks[] = {1, 7, 16, 64, 512};
    for (const D& d : kDims) {
        const int64_t lda = d.k + 3, ldc = d.n + 5;
        auto A = testutil::rnd((size_t)(d.m * lda), 21), B = testutil::rnd((size_t)(d.n * d.k), 22);
        auto bias = testutil::rnd((size_t)d.n, 23);
        const bool big = d.m * d.n * d.k > 300000;  // reduced: one layout, two chunks (scalar twin under qemu)
        for (bool trans : {false, true}) {
            if (testutil::reduced_shapes() && big && trans) continue;
            const PackedBH p = gemm_pack_b_h(d.k, d.n, B.data(), trans ? d.k : d.n, trans);
            for (int ch : chunks) {
                if (testutil::reduced_shapes() && big && ch != 16 && ch != 7) continue;
                for (int epi = 0; epi < 3; ++epi) {
                    if (testutil::reduced_shapes() && epi != (ch % 3)) continue;
                    const float* bp = epi == 0 ? nullptr : bias.data();
                    const Act act = epi == 2 ? Act::relu : Act::none;
                    INFO("m " << d.m << " n " << d.n << " k " << d.k << " trans " << trans << " chunk " << ch << " epi " << epi);
                    std::vector<float> c(d.m * ldc, 7.f), r(d.m * ldc, 7.f);
                    gemm_f16_packed_chunk(d.m, A.data(), lda, p, bp, act, c.data(), ldc, ch);
                    gemm_f16_packed_plain(d.m, A.data(), lda, p, bp, act, r.data(), ldc, ch);
                    REQUIRE(std::memcmp(c.data(), r.data(), c.size() * 4) == 0);  // padding columns untouched too
                }
            }
        }
    }
}

TEST_CASE("fp16 FMA GEMM: 1, 2 and 3 threads give the same bits", "[kernel][f16][threads]") {
    const D d{45, 77, 700};
    auto A = testutil::rnd((size_t)(d.m * d.k), 31), B = testutil::rnd((size_t)(d.k * d.n), 32);
    auto bias = testutil::rnd((size_t)d.n, 33);
    const PackedBH p = gemm_pack_b_h(d.k, d.n, B.data(), d.n, false);
    std::vector<float> c1(d.m * d.n), c;
    set_num_threads(1);
    gemm_f16_packed(d.m, A.data(), d.k, p, bias.data(), Act::relu, c1.data(), d.n);
    for (int t : {2, 3}) {
        set_num_threads(t);
        c.assign(c1.size(), 0.f);
        gemm_f16_packed(d.m, A.data(), d.k, p, bias.data(), Act::relu, c.data(), d.n);
        CHECK(std::memcmp(c.data(), c1.data(), c.size() * 4) == 0);
    }
    set_num_threads(2);
}

// Error against the fp32 GEMM (double-accumulated reference on the unrounded A, B, plus bias),
// worst over kDims (reduced shapes: without 64x256x1024), for each chunk length; "floor": the same with A and B rounded to fp16 but
// accumulated exactly (what no accumulation scheme can beat). Inputs: A and B uniform in [-1, 1)
// (as docs/arm.md's fp16-storage table), and A in [0, 4) (post-ReLU-like, partial sums grow
// without cancelling: the hard case for fp16 accumulation).
TEST_CASE("fp16 FMA GEMM: error against fp32 per chunk length", "[kernel][f16]") {
    set_num_threads(2);
    const int chunks[] = {4, 8, 16, 32, 64, 128, 512};
    for (int input = 0; input < 2; ++input) {
        std::vector<double> worst(std::size(chunks), 0.0);
        double floor_err = 0;
        for (const D& d : kDims) {
            if (testutil::reduced_shapes() && d.m * d.n * d.k > 10000000) continue;  // the double reference under qemu
            auto A = testutil::rnd((size_t)(d.m * d.k), 41), B = testutil::rnd((size_t)(d.k * d.n), 42);
            auto bias = testutil::rnd((size_t)d.n, 43);
            if (input == 1)
                for (float& a : A) a = 2.f * (a + 1.f);
            std::vector<float> ref(d.m * d.n), fl(d.m * d.n), Ar(A.size()), Br(B.size());
            gemm_f32_ref(d.m, d.n, d.k, A.data(), d.k, false, B.data(), d.n, false, 0.f, ref.data(), d.n);
            for (size_t i = 0; i < A.size(); ++i) Ar[i] = round_a(A[i]);
            for (size_t i = 0; i < B.size(); ++i) Br[i] = gemm_round_f16(B[i]);
            gemm_f32_ref(d.m, d.n, d.k, Ar.data(), d.k, false, Br.data(), d.n, false, 0.f, fl.data(), d.n);
            for (int64_t i = 0; i < d.m * d.n; ++i) ref[i] += bias[i % d.n], fl[i] += bias[i % d.n];
            floor_err = std::max(floor_err, rel_to_max(fl, ref));
            const PackedBH p = gemm_pack_b_h(d.k, d.n, B.data(), d.n, false);
            for (size_t c = 0; c < std::size(chunks); ++c) {
                std::vector<float> out(d.m * d.n);
                gemm_f16_packed_chunk(d.m, A.data(), d.k, p, bias.data(), Act::none, out.data(), d.n, chunks[c]);
                worst[c] = std::max(worst[c], rel_to_max(out, ref));
            }
        }
        std::printf("fp16 FMA GEMM, A in %s: fp16-input floor %.3g; chunk:", input ? "[0, 4)" : "[-1, 1)", floor_err);
        for (size_t c = 0; c < std::size(chunks); ++c) std::printf(" %d %.3g", chunks[c], worst[c]);
        std::printf("\n");
        for (size_t c = 0; c < std::size(chunks); ++c) {
            CHECK(worst[c] >= floor_err * 0.5);  // rounding must show; a chunk sum is never better than exact
            if (chunks[c] == kGemmF16Chunk) CHECK(worst[c] < 2e-3);
        }
    }
}

TEST_CASE("fp16 FMA GEMM: K = 0 gives act(bias); an activation beyond fp16 gives inf", "[kernel][f16]") {
    set_num_threads(2);
    const float bias[3] = {1.5f, -2.f, 0.25f};
    const PackedBH p0 = gemm_pack_b_h(0, 3, nullptr, 3, false);
    std::vector<float> c(6, 9.f);
    gemm_f16_packed(2, nullptr, 0, p0, bias, Act::relu, c.data(), 3);
    CHECK(c == std::vector<float>{1.5f, 0.f, 0.25f, 1.5f, 0.f, 0.25f});
    const float A[2] = {70000.f, 1.f}, B[2] = {1.f, 1.f};  // 70000 > 65504: fp16 inf
    const PackedBH p = gemm_pack_b_h(2, 1, B, 1, false);
    float out = 0.f;
    gemm_f16_packed(1, A, 2, p, nullptr, Act::none, &out, 1);
    CHECK(std::isinf(out));
    CHECK_THROWS(gemm_f16_packed_chunk(1, A, 2, p, nullptr, Act::none, &out, 1, 0));
}
namespace {
struct CG {
    Conv2dGeom g;
    int n, h, w;
};
// 1x1 plain, 1x1 stride 2, 3x3/2 pad 1, stem-like 7x7/2 (cin 3), dilated, grouped, K = 600 and
// 630 across the 512-deep k-block, a wide map (several column blocks).
const CG kConvs[] = {
    {{16, 24, 1, 1, 1, 1, 0, 0, 1, 1, 1}, 2, 9, 13},   {{12, 20, 1, 1, 2, 2, 0, 0, 1, 1, 1}, 1, 11, 10},
    {{32, 17, 3, 3, 2, 2, 1, 1, 1, 1, 1}, 1, 15, 14},  {{3, 20, 7, 7, 2, 2, 3, 3, 1, 1, 1}, 1, 23, 31},
    {{8, 16, 3, 3, 1, 1, 2, 2, 2, 2, 1}, 1, 11, 12},   {{16, 16, 3, 3, 1, 1, 1, 1, 1, 1, 4}, 2, 10, 10},
    {{600, 12, 1, 1, 1, 1, 0, 0, 1, 1, 1}, 1, 5, 7},   {{70, 9, 3, 3, 1, 1, 1, 1, 1, 1, 1}, 1, 6, 6},
    {{24, 40, 1, 1, 1, 1, 0, 0, 1, 1, 1}, 1, 30, 41},
};
// Naive conv in double on the unrounded operands (+ bias, no act).
std::vector<float> conv_ref(const Conv2dShape& s, const std::vector<float>& x, const std::vector<float>& w,
                            const float* bias) {
    const Conv2dGeom& g = s.g;
    const int opg = g.cout / g.groups, cpg = g.cin / g.groups, OH = s.oh(), OW = s.ow();
    std::vector<float> y((size_t)s.n * g.cout * OH * OW);
    for (int n = 0; n < s.n; ++n)
        for (int co = 0; co < g.cout; ++co)
            for (int oh = 0; oh < OH; ++oh)
                for (int ow = 0; ow < OW; ++ow) {
                    double acc = bias ? bias[co] : 0.0;
                    for (int ci = 0; ci < cpg; ++ci)
                        for (int i = 0; i < g.kh; ++i)
                            for (int j = 0; j < g.kw; ++j) {
                                const int ih = oh * g.sh - g.ph + i * g.dh, iw = ow * g.sw - g.pw + j * g.dw;
                                if (ih < 0 || ih >= s.h || iw < 0 || iw >= s.w) continue;
                                acc += (double)x[(((size_t)n * g.cin + (co / opg) * cpg + ci) * s.h + ih) * s.w + iw] *
                                       w[(((size_t)co * cpg + ci) * g.kh + i) * g.kw + j];
                            }
                    y[(((size_t)n * g.cout + co) * OH + oh) * OW + ow] = (float)acc;
                }
    return y;
}
}  // namespace

TEST_CASE("fp16 FMA conv equals its scalar fp16 twin bit for bit; threads agree; error bounded", "[kernel][f16][conv]") {
    Arena arena;
    double worst = 0;
    uint32_t seed = 60;
    for (const CG& c : kConvs) {
        const Conv2dShape s{c.g, c.n, c.h, c.w};
        const size_t xs = (size_t)c.n * c.g.cin * c.h * c.w, ys = (size_t)c.n * c.g.cout * s.oh() * s.ow();
        auto x = testutil::rnd(xs, seed++), w = testutil::rnd((size_t)c.g.cout * (c.g.cin / c.g.groups) * c.g.kh * c.g.kw, seed++);
        auto bias = testutil::rnd((size_t)c.g.cout, seed++), res = testutil::rnd(ys, seed++);
        const PackedConvH p = conv2d_pack_h(c.g, w.data());
        for (int epi = 0; epi < 3; ++epi) {
            const float* bp = epi == 0 ? nullptr : bias.data();
            const float* rp = epi == 2 ? res.data() : nullptr;
            const Act act = epi == 2 ? Act::relu : Act::none;
            INFO("cin " << c.g.cin << " cout " << c.g.cout << " k " << c.g.kh << " s " << c.g.sh << " d " << c.g.dh
                        << " groups " << c.g.groups << " epi " << epi);
            std::vector<float> r(ys, 7.f);
            conv2d_nchw_f16_plain(s, x.data(), w.data(), bp, rp, act, r.data());
            for (int t : {1, 2, 3}) {
                set_num_threads(t);
                std::vector<float> y(ys, 7.f);
                conv2d_nchw_f16(s, x.data(), p, bp, rp, act, y.data(), arena);
                REQUIRE(std::memcmp(y.data(), r.data(), ys * 4) == 0);
            }
        }
        std::vector<float> yb(ys);
        conv2d_nchw_f16(s, x.data(), p, bias.data(), nullptr, Act::none, yb.data(), arena);
        worst = std::max(worst, rel_to_max(yb, conv_ref(s, x, w, bias.data())));
    }
    set_num_threads(2);
    std::printf("fp16 FMA conv: worst max|y - y32| / max|y32| %.3g\n", worst);
    CHECK(worst < 2e-3);
    CHECK(worst > 1e-5);  // fp16 rounding must show
}
#endif
