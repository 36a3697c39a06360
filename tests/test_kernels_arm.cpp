// Properties the aarch64 port relies on (docs/arm.md), checked in every build, x86 and ARM:
//  - fp16 conversions (engine/simd.h) round to nearest even, agree with the hardware converter;
//  - the opt-in fp16-weight GEMM (gemm_pack_b_f16) equals the fp32 GEMM on fp16-rounded weights
//    bit for bit, on every ISA, and its error against the fp32 result is measured and bounded;
//  - the GEMM and the direct conv give the scalar kernels' bits on every ISA (same fma chains);
//  - voxel pooling (simd::Vec) matches its naive twin;
//  - softmax's vector exp (AVX-512, AVX2, NEON) is one operation sequence: every ISA equals the
//    same scalar model bit for bit, and the softmax rows follow the documented summation order;
//  - on aarch64, the start-up CPU feature check ran (engine/cpu_features.cpp).
#include <catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/softmax.h"
#include "engine/kernels/voxel_pool.h"
#include "engine/kernels/winograd_simd.h"
#include "engine/parallel.h"
#include "engine/simd.h"
#include "kernel_test_util.h"
#if defined(__F16C__)
#include <immintrin.h>
#endif

#include "engine/cpu_features.h"

extern "C" int p3d_cpu_features_checked;

using namespace p3d;
using testutil::isas;
using testutil::rnd;

namespace {

// The hardware float -> fp16 conversion where the build has one (round to nearest even).
bool hw_to_half(float f, uint16_t& h) {
#if defined(__aarch64__)
    const __fp16 x = (__fp16)f;
    std::memcpy(&h, &x, 2);
    return true;
#elif defined(__F16C__)
    h = (uint16_t)_cvtss_sh(f, _MM_FROUND_TO_NEAREST_INT);
    return true;
#else
    (void)f, (void)h;
    return false;
#endif
}

// Every fp16 value but NaN survives half -> float -> half; the float is the exact value.
TEST_CASE("fp16 conversions: exact widening, round to nearest even, same as the hardware", "[kernel][f16]") {
    for (uint32_t h = 0; h < 65536; ++h) {
        if ((h & 0x7c00u) == 0x7c00u && (h & 0x3ffu)) continue;  // NaN payloads: checked below
        const float f = simd::half_to_float((uint16_t)h);
        REQUIRE(simd::float_to_half(f) == h);
    }
    CHECK(simd::half_to_float(0x3c00) == 1.f);
    CHECK(simd::half_to_float(0x0001) == 0x1p-24f);
    CHECK(simd::half_to_float(0x7bff) == 65504.f);
    CHECK(std::isnan(simd::half_to_float(simd::float_to_half(std::nanf("")))));
    CHECK(simd::float_to_half(65520.f) == 0x7c00);   // the tie above the largest half: inf
    CHECK(simd::float_to_half(65519.f) == 0x7bff);
    CHECK(simd::float_to_half(1.f + 0x1p-11f) == 0x3c00);  // tie: even mantissa kept
    CHECK(simd::float_to_half(1.f + 3 * 0x1p-11f) == 0x3c02);
    std::vector<float> v = rnd(20000, 7);
    for (size_t i = 0; i < v.size(); ++i) v[i] = std::ldexp(v[i], (int)(i % 40) - 28);  // 2^-28 .. 2^11
    int compared = 0;
    for (float f : v) {
        uint16_t hw;
        if (!hw_to_half(f, hw)) break;
        if (std::fabs(f) < 0x1p-14f) continue;  // fp16 subnormals: the flush mode decides (FTZ on)
        REQUIRE(simd::float_to_half(f) == hw);
        ++compared;
    }
#if defined(__aarch64__) || defined(__F16C__)
    CHECK(compared > 10000);
#endif
}

double rel_to_max(const std::vector<float>& a, const std::vector<float>& b) {
    return testutil::rel_err(a, b);
}

TEST_CASE("fp16-weight GEMM: equals the fp32 GEMM on rounded weights, every ISA; error vs fp32", "[kernel][f16]") {
    set_num_threads(2);
    struct D {
        int64_t m, n, k;
    };
    const D dims[] = {{1, 1, 1}, {9, 13, 7}, {8, 12, 385}, {37, 100, 256}, {64, 256, 1024}};
    double worst = 0;
    for (const D& d : dims) {
        auto A = rnd((size_t)(d.m * d.k), 11), B = rnd((size_t)(d.k * d.n), 12), bias = rnd((size_t)d.n, 13);
        std::vector<float> Br(B.size());
        for (size_t i = 0; i < B.size(); ++i) Br[i] = gemm_round_f16(B[i]);
        for (KernelIsa isa : isas()) {
            INFO("m " << d.m << " n " << d.n << " k " << d.k << " isa " << isa_name(isa));
            const PackedB p32 = gemm_pack_b(d.k, d.n, B.data(), d.n, false, isa);
            const PackedB pr = gemm_pack_b(d.k, d.n, Br.data(), d.n, false, isa);
            const PackedB p16 = gemm_pack_b_f16(d.k, d.n, B.data(), d.n, false, isa);
            REQUIRE(p16.f16);
            CHECK(p16.panels.numel() * 2 >= pr.panels.numel());
            CHECK(p16.panels.numel() * 2 <= pr.panels.numel() + 1);
            std::vector<float> c32(d.m * d.n), cr(d.m * d.n), c16(d.m * d.n, std::nanf(""));
            gemm_f32_packed(d.m, A.data(), d.k, p32, bias.data(), Act::none, c32.data(), d.n);
            gemm_f32_packed(d.m, A.data(), d.k, pr, bias.data(), Act::none, cr.data(), d.n);
            gemm_f32_packed(d.m, A.data(), d.k, p16, bias.data(), Act::none, c16.data(), d.n);
            CHECK(std::memcmp(c16.data(), cr.data(), c16.size() * 4) == 0);
            const double e = rel_to_max(c16, c32);
            worst = std::max(worst, e);
            // weights rounded by <= 2^-11 relative; random signs: the error grows like sqrt(k)
            CHECK(e < 2e-3);
            if (d.k >= 7) CHECK(e > 0.0);  // random weights: some rounding must show
        }
    }
    std::printf("fp16-weight GEMM: worst max|C16 - C32| / max|C32| = %.3g\n", worst);
}

TEST_CASE("GEMM and direct conv: every ISA gives the scalar kernels' bits", "[kernel][isa]") {
    set_num_threads(2);
    {
        const int64_t M = 29, N = 70, K = 400;
        auto A = rnd(M * K, 1), B = rnd(K * N, 2);
        std::vector<float> ref(M * N, 0.f);
        gemm_f32(M, N, K, A.data(), K, false, B.data(), N, false, 0.f, ref.data(), N, KernelIsa::scalar);
        for (KernelIsa isa : isas()) {
            INFO("isa " << isa_name(isa));
            std::vector<float> c(M * N, 0.f);
            gemm_f32(M, N, K, A.data(), K, false, B.data(), N, false, 0.f, c.data(), N, isa);
            CHECK(std::memcmp(c.data(), ref.data(), c.size() * 4) == 0);
        }
    }
    // stride 2 over 53 columns: whole stride-2 B-panel rows (the AVX-512 / NEON gathers of put_run)
    for (int st : {1, 2}) {
        Conv2dGeom g;
        g.cin = 13, g.cout = 21, g.kh = g.kw = 3, g.ph = g.pw = 1, g.sh = g.sw = st;
        const int W = st == 1 ? 23 : 53;
        Conv2dShape s{g, 2, 17, W};
        auto x = rnd((size_t)2 * 13 * 17 * W, 3), w = rnd((size_t)21 * 13 * 9, 4), b = rnd(21, 5);
        Arena arena;
        std::vector<float> ref((size_t)2 * 21 * s.oh() * s.ow());
        const PackedConv ps = conv2d_pack(g, w.data(), KernelIsa::scalar, WinoMode::never);
        conv2d_nchw_f32(s, x.data(), ps, b.data(), nullptr, Act::relu, ref.data(), arena, true);
        for (KernelIsa isa : isas()) {
            INFO("isa " << isa_name(isa) << " stride " << st);
            const PackedConv pc = conv2d_pack(g, w.data(), isa, WinoMode::never);
            std::vector<float> y(ref.size(), std::nanf(""));
            conv2d_nchw_f32(s, x.data(), pc, b.data(), nullptr, Act::relu, y.data(), arena, true);
            CHECK(std::memcmp(y.data(), ref.data(), y.size() * 4) == 0);
            std::fill(y.begin(), y.end(), std::nanf(""));  // the im2col packing itself (put_run), not the phased copy
            conv2d_implicit_gemm_f32(s, x.data(), pc, b.data(), nullptr, Act::relu, y.data(), arena);
            CHECK(std::memcmp(y.data(), ref.data(), y.size() * 4) == 0);
        }
    }
}

// Winograd's vector moves (engine/kernels/winograd_simd.h: NEON LD4 / UZP / ZIP, AVX shuffles) move
// data only, so each must give exactly the lane layout it documents, for every clipped range.
template <int TM>
static void check_wino_moves() {
    using V = simd::Vec;
    constexpr int W = V::W, N = TM + 2, L = TM * W + 2;
    std::mt19937 rng(7 + TM);
    std::uniform_real_distribution<float> u(-1.f, 1.f);
    std::vector<float> p(L + 8);
    for (auto& x : p) x = u(rng);
    int cases = 0;
    for (int lo = 0; lo <= L; ++lo)
        for (int hi = lo; hi <= L; ++hi) {
            V d[N];
            wino_load_row<TM, V>(p.data(), lo, hi, d);
            for (int j = 0; j < N; ++j) {
                alignas(64) float got[W];
                d[j].store(got);
                for (int l = 0; l < W; ++l) {
                    const int e = TM * l + j;
                    const float want = (e >= lo && e < hi) ? p[e] : 0.f;
                    if (std::memcmp(&got[l], &want, sizeof(float)) != 0)
                        FAIL("wino_load_row<" << TM << "> lo " << lo << " hi " << hi << " d[" << j << "][" << l << "]");
                }
            }
            ++cases;
        }
    V o[TM];
    for (int j = 0; j < TM; ++j) o[j] = V::load(p.data() + j);
    std::vector<float> out(TM * W, -7.f);
    wino_rows_to_pixels<TM, V>(o, out.data());
    for (int l = 0; l < W; ++l)
        for (int j = 0; j < TM; ++j) REQUIRE(std::memcmp(&out[TM * l + j], &p[j + l], sizeof(float)) == 0);
    for (uint32_t m = 0; m < (1u << W) && m < 4096u; m = m * 3 + 1) {
        const V a = V::load(p.data()), b = V::load(p.data() + W);
        alignas(64) float got[W];
        wino_blend<V>(m, a, b).store(got);
        for (int l = 0; l < W; ++l) REQUIRE(got[l] == ((m >> l & 1u) ? p[W + l] : p[l]));
    }
    INFO("W " << W << " TM " << TM << " " << cases << " ranges");
    REQUIRE(cases > 0);
}

TEST_CASE("Winograd row loads, lane blend and pixel stores give the documented lanes (simd::Vec)", "[kernel][winograd]") {
    check_wino_moves<4>();
    check_wino_moves<6>();
}

TEST_CASE("voxel_pool_csr_f32 (simd::Vec) matches its naive twin", "[kernel][voxel]") {
    set_num_threads(2);
    struct K {
        int64_t P, HW, C, V;
    };
    for (const K& k : {K{1, 1, 1, 1}, K{300, 37, 5, 11}, K{2000, 100, 67, 64}, K{4096, 512, 80, 1000}}) {
        INFO("P " << k.P << " HW " << k.HW << " C " << k.C << " V " << k.V);
        VoxelPoolShape s{k.P, k.HW, k.C, k.V};
        std::vector<int32_t> voxel(k.P);
        auto r = rnd((size_t)k.P, 21);
        for (int64_t p = 0; p < k.P; ++p) voxel[p] = r[p] < -0.6f ? -1 : (int32_t)((r[p] + 1.f) * 0.5f * (k.V - 1) + 0.5f);
        // CSR: per cell, its points in ascending order (the order the twin adds them)
        std::vector<int32_t> off(k.V + 1, 0), pt, pix;
        for (int64_t p = 0; p < k.P; ++p)
            if (voxel[p] >= 0) ++off[voxel[p] + 1];
        for (int64_t v = 0; v < k.V; ++v) off[v + 1] += off[v];
        pt.resize(off[k.V]), pix.resize(off[k.V]);
        std::vector<int32_t> fill(off.begin(), off.end() - 1);
        for (int64_t p = 0; p < k.P; ++p)
            if (voxel[p] >= 0) pt[fill[voxel[p]]] = (int32_t)p, pix[fill[voxel[p]]++] = (int32_t)(p % k.HW);
        auto prob = rnd((size_t)k.P, 22), ctx = rnd((size_t)(k.C * k.HW), 23);
        std::vector<float> feat(k.P * k.C), ref(k.C * k.V), ctx_t(k.HW * k.C), out(k.C * k.V, std::nanf(""));
        voxel_pool_f32_ref(s, voxel.data(), prob.data(), ctx.data(), feat.data(), ref.data());
        voxel_pool_csr_f32(s, off.data(), pt.data(), pix.data(), prob.data(), ctx.data(), ctx_t.data(), out.data());
        CHECK(testutil::rel_err(out, ref) < 1e-6);
    }
}

const float kInf = std::numeric_limits<float>::infinity();

std::vector<float> randv(size_t n, uint32_t seed, float lo, float hi) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(lo, hi);
    std::vector<float> v(n);
    for (auto& x : v) x = u(rng);
    return v;
}

bool bits_equal(const std::vector<float>& a, const std::vector<float>& b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

// Lanes of the vector exp / softmax sums the kernels run (engine/kernels/softmax.cpp): 16 AVX-512,
// 8 AVX2, 4 NEON, 1 (std::exp) scalar. A dispatch build names the path it picked.
int softmax_lanes() {
    if (const char* p = dispatch_path())
        return std::strcmp(p, "avx512") == 0 ? 16 : std::strcmp(p, "avx2") == 0 ? 8 : 1;
#if defined(__AVX512F__)
    return 16;
#elif defined(__AVX2__) && defined(__FMA__)
    return 8;
#elif defined(__aarch64__)
    return 4;
#else
    return 1;
#endif
}

// The vector exp's operation sequence in scalar code (softmax.cpp: clamp with x86's min/max NaN
// rule, n = round-to-even(x log2 e), two-part ln 2 reduction, degree-5 polynomial by fma, times 2^n
// from the exponent bits, 0 below kExpLo). noinline: the final product must not be fused into a
// caller's sum. lanes == 1: the scalar path (std::exp, 0 below kExpLo).
__attribute__((noinline)) float exp_model(float x, int lanes) {
    const float hi = 88.0f, lo = -87.3365447505531f;
    if (lanes == 1) return x < lo ? 0.f : std::exp(x);
    const bool under = x < lo;
    x = x < hi ? x : hi;
    x = x > lo ? x : lo;
    const float n = std::nearbyint(x * 1.44269504088896341f);
    float r = std::fma(-n, 0.693359375f, x);
    r = std::fma(-n, -2.12194440e-4f, r);
    float p = 1.9875691500e-4f;
    p = std::fma(p, r, 1.3981999507e-3f);
    p = std::fma(p, r, 8.3334519073e-3f);
    p = std::fma(p, r, 4.1665795894e-2f);
    p = std::fma(p, r, 1.6666665459e-1f);
    p = std::fma(p, r, 5.0000001201e-1f);
    const float r2 = r * r;
    p = std::fma(p, r2, r + 1.f);
    const uint32_t bits = (uint32_t)((int32_t)n + 127) << 23;
    float two_n;
    std::memcpy(&two_n, &bits, 4);
    const float y = p * two_n;
    return under ? 0.f : y;
}

// The fixed summation order of softmax.cpp's exp_sub_sum: lane l adds the terms i = l mod lanes in
// order, then the ISA's hsum: NEON (a0 + a1) + (a2 + a3); AVX2 / AVX-512 halving (a_i + a_{i+W/2}
// down to one); scalar: one running sum.
__attribute__((noinline)) float lane_sum_model(const std::vector<float>& e, int lanes) {
    std::vector<float> acc((size_t)lanes, 0.f);
    for (size_t i = 0; i < e.size(); ++i) acc[i % lanes] += e[i];
    if (lanes == 4) return (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (int w = lanes / 2; w >= 1; w /= 2)
        for (int l = 0; l < w; ++l) acc[l] = acc[l] + acc[l + w];
    return acc[0];
}

uint32_t bits_of(float f) {
    uint32_t b;
    std::memcpy(&b, &f, 4);
    return b;
}

TEST_CASE("exp_f32 is the vector exp's operation sequence, bit for bit, at every length", "[kernel][softmax]") {
    const int lanes = softmax_lanes();
    INFO("lanes " << lanes);
    std::vector<float> x;
    for (float v = -90.f; v <= 90.f; v += 0.00731f) x.push_back(v);
    const float lo = -87.3365447505531f;
    for (float v : {lo, 88.f, -88.f, -87.33f, -87.34f, 0.f, -0.f, 1e-30f, -1e-30f, 0x1p-140f, 1e30f, -1e30f, kInf,
                    -kInf, std::numeric_limits<float>::quiet_NaN(), 88.72f, 89.f})
        x.push_back(v);
    for (int k = 1; k <= 40; ++k) {  // around the lower clamp, the 2^-126 edge (subnormal results)
        x.push_back(std::nextafter(lo, 0.f) + (float)k * 1e-6f);
        x.push_back(std::nextafter(lo, -kInf) - (float)k * 1e-6f);
    }
    for (float v = -0.5f; v <= 0.5f; v += 1.f / 1024) x.push_back(v);  // n = 0 and the ties of x log2 e
    std::vector<float> y(x.size());
    exp_f32((int64_t)x.size(), x.data(), y.data());
    size_t bad = 0, differs_from_std = 0;
    for (size_t i = 0; i < x.size(); ++i) {
        const float e = exp_model(x[i], lanes);
        if (bits_of(y[i]) != bits_of(e)) {
            if (bad++ < 5) UNSCOPED_INFO("x " << x[i] << ": got " << y[i] << " model " << e);
        }
        if (!std::isnan(x[i]) && bits_of(e) != bits_of(exp_model(x[i], 1))) ++differs_from_std;
    }
    CHECK(bad == 0);
    // the model is not std::exp on a vector build (else the check above would not see the kernel)
    if (lanes > 1) CHECK(differs_from_std > 1000);
    // short and unaligned arrays (the tail paths): same bits, nothing written past n
    for (int64_t n : {1, 2, 3, 4, 5, 7, 8, 9, 15, 16, 17, 31, 33}) {
        for (size_t at : {size_t(0), size_t(1), size_t(3), size_t(13)}) {
            std::vector<float> out((size_t)n + 8, 12345.f);
            exp_f32(n, x.data() + 1000 * at + 7 * (size_t)n, out.data() + 1);
            INFO("n " << n << " at " << at);
            CHECK(out[0] == 12345.f);
            for (int64_t i = 0; i < n; ++i)
                CHECK(bits_of(out[1 + i]) == bits_of(exp_model(x[1000 * at + 7 * (size_t)n + (size_t)i], lanes)));
            for (size_t i = (size_t)n + 1; i < out.size(); ++i) CHECK(out[i] == 12345.f);
        }
    }
    // special values: below kExpLo exactly 0, above 88 saturated at exp(88); NaN gives exp(88) on the
    // vector paths (x86's min/max return the second operand for NaN), NaN on the scalar one
    const float sp[5] = {-kInf, -88.f, kInf, 1e30f, std::numeric_limits<float>::quiet_NaN()};
    float ys[5];
    exp_f32(5, sp, ys);
    float e88 = 88.f;
    exp_f32(1, &e88, &e88);
    CHECK(ys[0] == 0.f);
    CHECK(ys[1] == 0.f);
    CHECK(std::fabs(e88 / std::exp(88.0) - 1) < 5e-7);
    if (lanes > 1) {
        CHECK(ys[2] == e88);
        CHECK(ys[3] == e88);
        CHECK(ys[4] == e88);
    } else {
        CHECK(std::isnan(ys[4]));
    }
}

TEST_CASE("exp_f32: max error against the correctly rounded exp", "[kernel][softmax]") {
    // 720k points evenly spread over [-87.33, 88] (every reduced argument r in [-ln2/2, ln2/2] many
    // times over); error in ulps of the float nearest exp(x)
    std::vector<float> x;
    for (double v = -87.33; v <= 88.0; v += 1.0 / 4099) x.push_back((float)v);
    std::vector<float> y(x.size());
    exp_f32((int64_t)x.size(), x.data(), y.data());
    double worst = 0;
    float at = 0;
    for (size_t i = 0; i < x.size(); ++i) {
        const double e = std::exp((double)x[i]);
        const double ulp = std::ldexp(1.0, std::ilogb((float)e) - 23);  // in double: no flush to zero
        const double u = std::fabs((double)y[i] - e) / ulp;
        if (u > worst) worst = u, at = x[i];
    }
    std::printf("exp_f32 (%d lanes): max error %.3f ulp (at x = %.9g) over %zu points in [-87.33, 88]\n",
                softmax_lanes(), worst, at, x.size());
    CHECK(worst < 2.0);
}

TEST_CASE("softmax rows equal the documented exp and summation order bit for bit", "[kernel][softmax]") {
    const int lanes = softmax_lanes();
    uint32_t seed = 900;
    for (int64_t n : {1, 2, 3, 4, 5, 7, 8, 9, 15, 16, 17, 31, 32, 33, 100, 257})
        for (int mode = 0; mode < 2; ++mode) {
            const int64_t rows = 5;
            auto x = randv(rows * n, seed++, -30.f, 30.f);
            std::vector<float> add;
            if (mode) {
                add = randv(rows * n, seed++, -2.f, 2.f);
                auto pick = randv(add.size(), seed++, 0.f, 1.f);
                for (size_t i = 0; i < add.size(); ++i)
                    if (pick[i] < 0.3f) add[i] = -kInf;
            }
            std::vector<float> y(x.size(), 7.f);
            softmax_rows_f32(rows, n, x.data(), mode ? add.data() : nullptr, rows, y.data());
            std::vector<float> e(x.size());
            for (int64_t r = 0; r < rows; ++r) {
                std::vector<float> z(n), ez(n);
                float m = -kInf;
                for (int64_t j = 0; j < n; ++j) {
                    z[j] = mode ? x[r * n + j] + add[r * n + j] : x[r * n + j];
                    m = z[j] > m ? z[j] : m;
                }
                if (m == -kInf) {
                    for (int64_t j = 0; j < n; ++j) e[r * n + j] = 0.f;
                    continue;
                }
                for (int64_t j = 0; j < n; ++j) ez[j] = exp_model(z[j] - m, lanes);
                const float inv = 1.f / lane_sum_model(ez, lanes);
                for (int64_t j = 0; j < n; ++j) e[r * n + j] = ez[j] * inv;
            }
            INFO("n " << n << " mode " << mode << " lanes " << lanes);
            CHECK(bits_equal(y, e));
        }
}

#if defined(__x86_64__)
TEST_CASE("x86-64: the start-up CPU check ran; a dispatch build runs the kernels it picked", "[engine][isa]") {
    CHECK(p3d_cpu_features_checked == 1);
    const char* path = dispatch_path();
    INFO("P3D_ARCH=" << build_arch() << ", kernels " << isa_name(KernelIsa::best));
    if (std::string(build_arch()) == "dispatch") {
        REQUIRE(path != nullptr);
        CHECK(std::string(path) == isa_name(KernelIsa::best));
        const char* want = std::getenv("P3D_ISA");
        if (want && *want && std::string(want) != "best") CHECK(std::string(path) == want);
    } else {
        CHECK(path == nullptr);
    }
}
#endif

#if defined(__aarch64__)
TEST_CASE("aarch64: the start-up CPU feature check ran and passed", "[engine][arm]") {
    CHECK(p3d_cpu_features_checked == 1);
    CHECK(std::string(simd::kIsa) == "neon");
    CHECK(resolve_isa(KernelIsa::best) == KernelIsa::neon);
}
#endif

}  // namespace
