// gemm_f32 / gemm_f32_packed against the naive twin gemm_f32_ref, for every micro-kernel family
// compiled into this build (the scalar one always).
#include <catch.hpp>

#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "alloc_counter.h"
#include "kernel_test_util.h"
#include "engine/kernels/gemm.h"
#include "engine/parallel.h"

using namespace p3d;
using testutil::isas;
using testutil::rnd;

namespace {

// max |a - b| / max(1, max |b|) over the m x n block with leading dimension ld.
double err(const float* a, const float* b, int64_t m, int64_t n, int64_t ld) {
    double e = 0, s = 1;
    for (int64_t i = 0; i < m; ++i)
        for (int64_t j = 0; j < n; ++j) {
            e = std::max(e, (double)std::fabs(a[i * ld + j] - b[i * ld + j]));
            s = std::max(s, (double)std::fabs(b[i * ld + j]));
        }
    return e / s;
}

struct Dims {
    int64_t m, n, k;
};
// Odd sizes, 1s, sizes around the tile widths (4, 6, 14 rows; 4, 16, 32 columns), K across the
// 384 K-block boundary.
const Dims kDims[] = {{1, 1, 1},   {1, 37, 5},   {13, 1, 9},   {14, 32, 16},  {15, 33, 17}, {29, 70, 3},
                      {6, 16, 385}, {45, 50, 700}, {100, 97, 64}, {3, 200, 1}, {130, 20, 31}, {7, 7, 0}};

}  // namespace

TEST_CASE("gemm_f32 matches gemm_f32_ref: transposes, beta, padded leading dims, every ISA", "[kernel][gemm]") {
    set_num_threads(2);
    for (const Dims& d : kDims)
        for (int ta = 0; ta < 2; ++ta)
            for (int tb = 0; tb < 2; ++tb)
                for (float beta : {0.f, 1.f, 0.5f}) {
                    const int64_t lda = (ta ? d.m : d.k) + 3, ldb = (tb ? d.k : d.n) + 1, ldc = d.n + 5;
                    auto A = rnd((size_t)lda * (ta ? d.k : d.m) + 1, 1), B = rnd((size_t)ldb * (tb ? d.n : d.k) + 1, 2);
                    auto C0 = rnd((size_t)ldc * d.m, 3);
                    auto R = C0;
                    gemm_f32_ref(d.m, d.n, d.k, A.data(), lda, ta, B.data(), ldb, tb, beta, R.data(), ldc);
                    for (KernelIsa isa : isas()) {
                        auto C = C0;
                        gemm_f32(d.m, d.n, d.k, A.data(), lda, ta, B.data(), ldb, tb, beta, C.data(), ldc, isa);
                        INFO("m " << d.m << " n " << d.n << " k " << d.k << " ta " << ta << " tb " << tb << " beta "
                                  << beta << " isa " << isa_name(isa));
                        CHECK(err(C.data(), R.data(), d.m, d.n, ldc) < 2e-6);
                        // the padding between rows (ldc > n) is never written
                        bool pad_ok = true;
                        for (int64_t i = 0; i < d.m; ++i)
                            for (int64_t j = d.n; j < ldc; ++j) pad_ok &= C[i * ldc + j] == C0[i * ldc + j];
                        CHECK(pad_ok);
                    }
                }
}

TEST_CASE("gemm_f32_packed: packed weights, bias, relu, every ISA", "[kernel][gemm]") {
    set_num_threads(2);
    for (const Dims& d : kDims)
        for (int tb = 0; tb < 2; ++tb)
            for (int mode = 0; mode < 3; ++mode) {  // 0: plain, 1: bias, 2: bias + relu
                const int64_t lda = d.k + 2, ldb = (tb ? d.k : d.n) + 3, ldc = d.n + 1;
                auto A = rnd((size_t)lda * d.m + 1, 4), B = rnd((size_t)ldb * (tb ? d.n : d.k) + 1, 5);
                auto bias = rnd((size_t)d.n, 6);
                std::vector<float> R((size_t)ldc * d.m, 0.f);
                gemm_f32_ref(d.m, d.n, d.k, A.data(), lda, false, B.data(), ldb, tb, 0.f, R.data(), ldc);
                for (int64_t i = 0; i < d.m; ++i)
                    for (int64_t j = 0; j < d.n; ++j) {
                        float& r = R[i * ldc + j];
                        if (mode >= 1) r += bias[j];
                        if (mode == 2) r = r > 0 ? r : 0;
                    }
                for (KernelIsa isa : isas()) {
                    PackedB pb = gemm_pack_b(d.k, d.n, B.data(), ldb, tb, isa);
                    std::vector<float> C((size_t)ldc * d.m, 0.f);
                    gemm_f32_packed(d.m, A.data(), lda, pb, mode ? bias.data() : nullptr,
                                    mode == 2 ? Act::relu : Act::none, C.data(), ldc);
                    INFO("m " << d.m << " n " << d.n << " k " << d.k << " tb " << tb << " mode " << mode << " isa "
                              << isa_name(isa));
                    CHECK(err(C.data(), R.data(), d.m, d.n, ldc) < 2e-6);
                }
            }
}

// A is read in place, except when its rows are a multiple of 4 KiB apart (they would share an
// L1 set): then each tile's rows are copied to a scratch panel first. Both give the same sums.
TEST_CASE("gemm_f32_packed: A rows 4 KiB apart (copied panels) equal A read in place, bit for bit", "[kernel][gemm]") {
    set_num_threads(2);
    const Dims dims[] = {{1, 5, 3}, {15, 33, 17}, {29, 70, 1000}, {45, 50, 700}, {130, 20, 31}};
    for (const Dims& d : dims)
        for (int64_t ld_far : {int64_t(1024), int64_t(2048)}) {
            auto A = rnd((size_t)d.m * d.k, 11), B = rnd((size_t)d.k * d.n, 12), bias = rnd((size_t)d.n, 13);
            std::vector<float> Af((size_t)ld_far * d.m, 0.f), R((size_t)d.m * d.n, 0.f);
            for (int64_t i = 0; i < d.m; ++i) std::copy(A.begin() + i * d.k, A.begin() + (i + 1) * d.k, Af.begin() + i * ld_far);
            gemm_f32_ref(d.m, d.n, d.k, A.data(), d.k, false, B.data(), d.n, false, 0.f, R.data(), d.n);
            for (int64_t i = 0; i < d.m; ++i)
                for (int64_t j = 0; j < d.n; ++j) R[i * d.n + j] = std::max(R[i * d.n + j] + bias[j], 0.f);
            for (KernelIsa isa : isas()) {
                PackedB pb = gemm_pack_b(d.k, d.n, B.data(), d.n, false, isa);
                std::vector<float> c_near((size_t)d.m * d.n), c_far((size_t)d.m * d.n);
                gemm_f32_packed(d.m, A.data(), d.k, pb, bias.data(), Act::relu, c_near.data(), d.n);
                gemm_f32_packed(d.m, Af.data(), ld_far, pb, bias.data(), Act::relu, c_far.data(), d.n);
                INFO("m " << d.m << " n " << d.n << " k " << d.k << " lda " << ld_far << " isa " << isa_name(isa));
                CHECK(err(c_far.data(), R.data(), d.m, d.n, d.n) < 2e-6);
                CHECK(std::memcmp(c_far.data(), c_near.data(), c_far.size() * 4) == 0);
                // gemm_f32 shares the row-major A path
                std::vector<float> g_near((size_t)d.m * d.n), g_far((size_t)d.m * d.n);
                gemm_f32(d.m, d.n, d.k, A.data(), d.k, false, B.data(), d.n, false, 0.f, g_near.data(), d.n, isa);
                gemm_f32(d.m, d.n, d.k, Af.data(), ld_far, false, B.data(), d.n, false, 0.f, g_far.data(), d.n, isa);
                CHECK(std::memcmp(g_far.data(), g_near.data(), g_far.size() * 4) == 0);
            }
        }
}

TEST_CASE("gemm outputs are bit-identical for 1, 2 and 3 threads", "[kernel][gemm][threads]") {
    const int64_t M = 173, N = 301, K = 450;
    auto A = rnd(M * K, 7), B = rnd(K * N, 8), bias = rnd(N, 9);
    for (KernelIsa isa : isas()) {
        PackedB pb = gemm_pack_b(K, N, B.data(), N, false, isa);
        std::vector<float> c1, p1;
        for (int t : {1, 2, 3}) {
            set_num_threads(t);
            std::vector<float> c(M * N, 0.f), p(M * N, 0.f);
            gemm_f32(M, N, K, A.data(), K, false, B.data(), N, false, 0.f, c.data(), N, isa);
            gemm_f32_packed(M, A.data(), K, pb, bias.data(), Act::relu, p.data(), N);
            if (t == 1) {
                c1 = c;
                p1 = p;
            } else {
                CHECK(std::memcmp(c.data(), c1.data(), c.size() * 4) == 0);
                CHECK(std::memcmp(p.data(), p1.data(), p.size() * 4) == 0);
            }
        }
    }
    set_num_threads(2);
}

TEST_CASE("gemm makes no heap allocation after the first call", "[kernel][gemm][alloc]") {
    set_num_threads(2);
    const int64_t M = 64, N = 96, K = 80;
    auto A = rnd(M * K, 1), B = rnd(K * N, 2);
    std::vector<float> C(M * N);
    PackedB pb = gemm_pack_b(K, N, B.data(), N, false);
    auto call = [&] {
        gemm_f32(M, N, K, A.data(), K, false, B.data(), K, true, 0.f, C.data(), N);
        gemm_f32_packed(M, A.data(), K, pb, nullptr, Act::none, C.data(), N);
    };
    call();
    CHECK(count_allocations([&] {
              call();
              call();
          }) == 0);
}
