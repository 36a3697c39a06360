// The fp16 FMA GEMM (engine/kernels/gemm_f16_neon.h, armv8.2 builds only; docs/arm.md "fp16 FMA"):
//  - the NEON kernel equals its scalar fp16 twin bit for bit (memcmp), for several chunk lengths,
//    tails in M, N and K, k-blocks, bias / ReLU and padded strides; and 1, 2, 3 threads agree;
//  - its error against the fp32 GEMM, per chunk length, for two inputs (printed: docs/arm.md's
//    table), bounded for the default chunk;
//  - the edges: K = 0 gives act(bias), an activation beyond the fp16 range gives inf;
//  - a build without FP16 vector arithmetic (armv8, x86-64) has no such function.
#include <catch.hpp>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <vector>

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
#endif
