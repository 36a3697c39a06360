#pragma once
// Shared helpers of the kernel tests: seeded random data, the ISAs this build can run, and the
// relative error used against the naive twins.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "engine/kernels/gemm.h"
#include "test_shapes.h"

namespace p3d::testutil {

// n floats uniform in [-1, 1), fixed seed.
inline std::vector<float> rnd(size_t n, uint32_t seed) {
    std::mt19937 g(seed);
    std::uniform_real_distribution<float> d(-1.f, 1.f);
    std::vector<float> v(n);
    for (auto& x : v) x = d(g);
    return v;
}

// Every micro-kernel family compiled into this build and supported by this CPU (scalar always).
inline std::vector<KernelIsa> isas() {
    std::vector<KernelIsa> v{KernelIsa::scalar};
    if (isa_available(KernelIsa::avx2)) v.push_back(KernelIsa::avx2);
    if (isa_available(KernelIsa::avx512)) v.push_back(KernelIsa::avx512);
    if (isa_available(KernelIsa::neon)) v.push_back(KernelIsa::neon);
    return v;
}

// Max |a - b| over max |b| (b: the reference).
inline double rel_err(const std::vector<float>& a, const std::vector<float>& b) {
    double m = 0, s = 1e-30;
    for (size_t i = 0; i < a.size(); ++i) {
        m = std::max(m, (double)std::fabs(a[i] - b[i]));
        s = std::max(s, (double)std::fabs(b[i]));
    }
    return m / s;
}

}  // namespace p3d::testutil
