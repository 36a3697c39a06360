// Properties the aarch64 port relies on (docs/arm.md), checked in every build, x86 and ARM:
//  - fp16 conversions (engine/simd.h) round to nearest even, agree with the hardware converter;
//  - the opt-in fp16-weight GEMM (gemm_pack_b_f16) equals the fp32 GEMM on fp16-rounded weights
//    bit for bit, on every ISA, and its error against the fp32 result is measured and bounded;
//  - the GEMM and the direct conv give the scalar kernels' bits on every ISA (same fma chains);
//  - voxel pooling (simd::Vec) matches its naive twin;
//  - on aarch64, the start-up CPU feature check ran (engine/cpu_features.cpp).
#include <catch.hpp>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/voxel_pool.h"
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
    Conv2dGeom g;
    g.cin = 13, g.cout = 21, g.kh = g.kw = 3, g.ph = g.pw = 1;
    Conv2dShape s{g, 2, 17, 23};
    auto x = rnd((size_t)2 * 13 * 17 * 23, 3), w = rnd((size_t)21 * 13 * 9, 4), b = rnd(21, 5);
    Arena arena;
    std::vector<float> ref((size_t)2 * 21 * s.oh() * s.ow());
    const PackedConv ps = conv2d_pack(g, w.data(), KernelIsa::scalar, WinoMode::never);
    conv2d_nchw_f32(s, x.data(), ps, b.data(), nullptr, Act::relu, ref.data(), arena, true);
    for (KernelIsa isa : isas()) {
        INFO("isa " << isa_name(isa));
        const PackedConv pc = conv2d_pack(g, w.data(), isa, WinoMode::never);
        std::vector<float> y(ref.size(), std::nanf(""));
        conv2d_nchw_f32(s, x.data(), pc, b.data(), nullptr, Act::relu, y.data(), arena, true);
        CHECK(std::memcmp(y.data(), ref.data(), y.size() * 4) == 0);
    }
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
