// The bf16 GEMM (engine/kernels/gemm_bf16.h): the rounding and the pair step against hand-worked
// values and, on a CPU with AVX512-BF16, against the instructions themselves; the kernel against
// its plain twin gemm_bf16_ref bit for bit (awkward shapes, odd K, strides, bias/relu, threads).
// In builds whose kernels are not AVX-512 the same tests run the plain emulation.
#include <catch.hpp>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "alloc_counter.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/parallel.h"
#include "kernel_test_util.h"

#if defined(__x86_64__)
#include <immintrin.h>
#endif

using namespace p3d;
using testutil::rnd;

namespace {
float from_bits(uint32_t u) {
    float f;
    std::memcpy(&f, &u, 4);
    return f;
}
uint32_t to_bits(float f) {
    uint32_t u;
    std::memcpy(&u, &f, 4);
    return u;
}
bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * 4) == 0;
}

#if defined(__x86_64__)
// The instructions, one lane at a time (compiled for AVX512-BF16 whatever the build flags).
__attribute__((target("avx512f,avx512bw,avx512bf16"))) uint16_t hw_cvt(float x) {
    const __m512 v = _mm512_set1_ps(x);
    const __m512i r = (__m512i)_mm512_cvtne2ps_pbh(v, v);
    return (uint16_t)_mm_cvtsi128_si32(_mm512_castsi512_si128(r));
}
__attribute__((target("avx512f,avx512bw,avx512bf16"))) float hw_dot2(float acc, uint16_t a0, uint16_t a1,
                                                                     uint16_t b0, uint16_t b1) {
    const __m512i a = _mm512_set1_epi32((int)((uint32_t)a0 | ((uint32_t)a1 << 16)));
    const __m512i b = _mm512_set1_epi32((int)((uint32_t)b0 | ((uint32_t)b1 << 16)));
    return _mm512_cvtss_f32(_mm512_dpbf16_ps(_mm512_set1_ps(acc), (__m512bh)a, (__m512bh)b));
}
#endif
}  // namespace

TEST_CASE("bf16_bits: nearest even, NaN quieted, denormals to signed zero, overflow to inf", "[kernel][bf16]") {
    // expected patterns worked by hand from the fp32 bits
    CHECK(bf16_bits(1.f) == 0x3f80);
    CHECK(bf16_bits(from_bits(0x3f808000)) == 0x3f80);  // tie, even below
    CHECK(bf16_bits(from_bits(0x3f818000)) == 0x3f82);  // tie, even above
    CHECK(bf16_bits(from_bits(0x3f808001)) == 0x3f81);  // above the tie
    CHECK(bf16_bits(from_bits(0x3f807fff)) == 0x3f80);  // below the tie
    CHECK(bf16_bits(-2.5f) == 0xc020);
    CHECK(bf16_bits(from_bits(0x00000001)) == 0x0000);  // smallest denormal
    CHECK(bf16_bits(from_bits(0x807fffff)) == 0x8000);  // largest negative denormal
    CHECK(bf16_bits(from_bits(0x00800000)) == 0x0080);  // smallest normal survives
    CHECK(bf16_bits(from_bits(0x7f7fffff)) == 0x7f80);  // rounds past the largest bf16
    CHECK(bf16_bits(from_bits(0x7f800000)) == 0x7f80);
    CHECK(bf16_bits(from_bits(0xff800000)) == 0xff80);
    CHECK(bf16_bits(from_bits(0x7f800001)) == 0x7fc0);  // signalling NaN -> quiet
    CHECK(bf16_bits(from_bits(0xffc12345)) == 0xffc1);
    CHECK(bf16_round(3.f) == 3.f);
    // the pair step: exact products, two roundings, flush to zero
    CHECK(bf16_dot2(1.f, 0x3f80, 0x4000, 0x4040, 0x4080) == 1.f + 8.f + 3.f);
    CHECK(bf16_dot2(0.f, 0x0080, 0, 0x3f00, 0) == 0.f);  // 2^-126 * 0.5: denormal result flushed
    CHECK(bf16_dot2(from_bits(0x00000010), 0, 0, 0, 0) == 0.f);  // denormal accumulator read as 0
    // 2^24 + 1 + 1: each product is added with its own rounding (ties to even)
    CHECK(bf16_dot2(16777216.f, 0x3f80, 0x3f80, 0x3f80, 0x3f80) == 16777216.f);
}

#if defined(__x86_64__)
TEST_CASE("bf16: the CPU's VCVTNE2PS2BF16 and VDPBF16PS equal bf16_bits and bf16_dot2", "[kernel][bf16]") {
    if (!__builtin_cpu_supports("avx512bf16")) {
        WARN("CPU lacks AVX512-BF16: instruction check skipped");
        return;
    }
    std::mt19937 g(77);
    int bad_cvt = 0, bad_dot = 0;
    for (int i = 0; i < 2000000; ++i) {
        const float x = from_bits((uint32_t)g());
        const uint16_t h = hw_cvt(x);
        bad_cvt += h != bf16_bits(x);
    }
    // operands of all magnitudes (random bits: NaN, inf, denormals, huge) and of similar ones
    // (cancellation, ties, tiny results)
    std::uniform_int_distribution<int> e(100, 150);
    auto near = [&] { return (uint16_t)(((g() & 1) << 15) | ((uint32_t)e(g) << 7) | (g() & 0x7f)); };
    for (int i = 0; i < 2000000; ++i) {
        const bool wide = i % 2 == 0;
        const uint16_t a0 = wide ? (uint16_t)g() : near(), a1 = wide ? (uint16_t)g() : near();
        const uint16_t b0 = wide ? (uint16_t)g() : near(), b1 = wide ? (uint16_t)g() : near();
        const float acc = wide ? from_bits((uint32_t)g()) : bf16_to_f32(near()) * (float)(g() % 7);
        const float r = hw_dot2(acc, a0, a1, b0, b1), t = bf16_dot2(acc, a0, a1, b0, b1);
        const bool both_nan = std::isnan(r) && std::isnan(t);
        if (!both_nan && to_bits(r) != to_bits(t)) {
            if (bad_dot < 5)
                UNSCOPED_INFO("acc " << std::hexfloat << acc << " a " << a0 << "," << a1 << " b " << b0 << "," << b1
                                     << " hw " << r << " twin " << t);
            ++bad_dot;
        }
    }
    CHECK(bad_cvt == 0);
    CHECK(bad_dot == 0);
}
#endif

namespace {
struct Dims {
    int64_t m, n, k;
};
// Odd sizes, 1s, around the 14x32 tile and the 16-column half tile, K odd (pair padding) and
// across the K-block boundary (384; 385 -> blocks 194 + 191).
const Dims kDims[] = {{1, 1, 1},     {1, 37, 5},    {13, 1, 9},   {14, 32, 16},  {15, 33, 17},  {29, 70, 3},
                      {6, 16, 385},  {45, 50, 700}, {100, 97, 64}, {3, 200, 1}, {130, 20, 31}, {7, 7, 0},
                      {28, 17, 1001}, {15, 48, 2}};
}  // namespace

TEST_CASE("gemm_f32_packed with bf16 weights equals gemm_bf16_ref bit for bit", "[kernel][bf16]") {
    set_num_threads(2);
    INFO("fast kernel: " << (gemm_bf16_available() ? "AVX512-BF16" : "plain emulation"));
    for (const Dims& d : kDims)
        for (int tb = 0; tb < 2; ++tb)
            for (int mode = 0; mode < 3; ++mode) {  // 0: plain, 1: bias, 2: bias + relu
                const int64_t lda = d.k + 3, ldb = (tb ? d.k : d.n) + 1, ldc = d.n + 2;
                auto A = rnd((size_t)lda * d.m + 1, 4), B = rnd((size_t)ldb * (tb ? d.n : d.k) + 1, 5);
                auto bias = rnd((size_t)d.n, 6);
                const float* bp = mode ? bias.data() : nullptr;
                const Act act = mode == 2 ? Act::relu : Act::none;
                auto C0 = rnd((size_t)ldc * d.m, 9);  // the padding columns must survive
                auto R = C0, C = C0;
                gemm_bf16_ref(d.m, d.n, d.k, A.data(), lda, B.data(), ldb, tb, bp, act, R.data(), ldc);
                PackedB pb = gemm_pack_b_bf16(d.k, d.n, B.data(), ldb, tb);
                gemm_f32_packed(d.m, A.data(), lda, pb, bp, act, C.data(), ldc);
                INFO("m " << d.m << " n " << d.n << " k " << d.k << " tb " << tb << " mode " << mode);
                CHECK(same_bits(C, R));
                // and near the fp32 product: |err| <= 2^-8 sum |a||b| (two roundings of 2^-9) + fp32 sums
                if (mode == 0 && d.k > 0) {
                    double worst = 0;
                    for (int64_t i = 0; i < d.m; ++i)
                        for (int64_t j = 0; j < d.n; ++j) {
                            double s = 0, sa = 0;
                            for (int64_t k = 0; k < d.k; ++k) {
                                const double a = A[i * lda + k], b = tb ? B[j * ldb + k] : B[k * ldb + j];
                                s += a * b, sa += std::fabs(a * b);
                            }
                            worst = std::max(worst, std::fabs(C[i * ldc + j] - s) / sa);
                        }
                    CHECK(worst < 1.0 / 128);
                }
            }
}

TEST_CASE("gemm_bf16_packed_b16: bf16_bits of gemm_bf16_packed's C, straight from the kernel", "[kernel][bf16]") {
    // every shape of kDims in one K-block (K <= gemm_bf16_kblock(K)), tails of 1..31 columns
    // (the one-vector and two-vector kernels' masked bf16 stores), padding columns untouched,
    // bias / relu, NaN / inf / denormal outputs, 1-3 threads
    for (const Dims& d : kDims) {
        if (d.k > gemm_bf16_kblock(d.k)) continue;
        for (int mode = 0; mode < 3; ++mode)
            for (int nt : {1, 2, 3}) {
                set_num_threads(nt);
                const int64_t lda = d.k + 3, ldc = d.n + 5;
                auto A = rnd((size_t)lda * d.m + 1, 31), B = rnd((size_t)d.k * d.n + 1, 32), bias = rnd((size_t)d.n, 33);
                if (d.m * lda > 8 && d.k > 0) {  // non-finite and tiny products in some rows
                    A[0] = std::numeric_limits<float>::infinity();
                    A[lda] = std::numeric_limits<float>::quiet_NaN();
                    if (d.m > 2) A[2 * lda] = 1e-30f;
                }
                const float* bp = mode ? bias.data() : nullptr;
                const Act act = mode == 2 ? Act::relu : Act::none;
                PackedB pb = gemm_pack_b_bf16(d.k, d.n, B.data(), d.n, false);
                REQUIRE(gemm_bf16_b16_fits(pb));
                std::vector<float> C((size_t)ldc * d.m, 0.f);
                gemm_f32_packed(d.m, A.data(), lda, pb, bp, act, C.data(), ldc);
                std::vector<uint16_t> H((size_t)ldc * d.m, 0xabcd);
                gemm_bf16_packed_b16(d.m, A.data(), lda, pb, bp, act, H.data(), ldc);
                int bad = 0;
                for (int64_t i = 0; i < d.m; ++i)
                    for (int64_t j = 0; j < ldc; ++j) {
                        const uint16_t want = j < d.n ? bf16_bits(C[i * ldc + j]) : uint16_t(0xabcd);
                        if (H[i * ldc + j] != want && bad++ < 4)
                            WARN("m " << i << " n " << j << ": " << H[i * ldc + j] << " vs " << want);
                    }
                INFO("m " << d.m << " n " << d.n << " k " << d.k << " mode " << mode << " threads " << nt);
                CHECK(bad == 0);
            }
    }
    set_num_threads(2);
    // several K-blocks do not fit (the caller rounds an fp32 C instead)
    auto B = rnd(3000 * 8, 34);
    CHECK_FALSE(gemm_bf16_b16_fits(gemm_pack_b_bf16(3000, 8, B.data(), 8, false)));
}

TEST_CASE("bf16 gemm: A rows 4 KiB apart, and odd leading dimensions", "[kernel][bf16]") {
    set_num_threads(2);
    const int64_t M = 45, N = 70, K = 333;
    for (int64_t lda : {K, int64_t(1024), int64_t(2048), K + 7}) {
        auto A = rnd((size_t)lda * M, 21), B = rnd((size_t)K * N, 22), bias = rnd(N, 23);
        std::vector<float> R((size_t)M * N), C((size_t)M * N);
        gemm_bf16_ref(M, N, K, A.data(), lda, B.data(), N, false, bias.data(), Act::relu, R.data(), N);
        PackedB pb = gemm_pack_b_bf16(K, N, B.data(), N, false);
        gemm_f32_packed(M, A.data(), lda, pb, bias.data(), Act::relu, C.data(), N);
        INFO("lda " << lda);
        CHECK(same_bits(C, R));
    }
}

TEST_CASE("bf16 gemm outputs are bit-identical for 1, 2 and 3 threads", "[kernel][bf16][threads]") {
    const int64_t M = 173, N = 301, K = 450;
    auto A = rnd(M * K, 7), B = rnd(K * N, 8), bias = rnd(N, 9);
    PackedB pb = gemm_pack_b_bf16(K, N, B.data(), K, true);
    std::vector<float> c1;
    for (int t : {1, 2, 3}) {
        set_num_threads(t);
        std::vector<float> c(M * N, 0.f);
        gemm_f32_packed(M, A.data(), K, pb, bias.data(), Act::relu, c.data(), N);
        if (t == 1)
            c1 = c;
        else
            CHECK(same_bits(c, c1));
    }
    set_num_threads(2);
}

TEST_CASE("bf16 gemm makes no heap allocation after the first call", "[kernel][bf16][alloc]") {
    set_num_threads(2);
    const int64_t M = 64, N = 96, K = 81;
    auto A = rnd(M * K, 1), B = rnd(K * N, 2);
    std::vector<float> C(M * N);
    PackedB pb = gemm_pack_b_bf16(K, N, B.data(), N, false);
    auto call = [&] { gemm_f32_packed(M, A.data(), K, pb, nullptr, Act::none, C.data(), N); };
    call();
    CHECK(count_allocations([&] {
              call();
              call();
          }) == 0);
}
