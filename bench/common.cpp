#include "bench/common.h"

#include <omp.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>

#include "engine/simd.h"

namespace p3d::bench {

// 12 independent FMA chains per thread hide the FMA latency on two FMA pipes.
static double fma_chain(int64_t iters) {
    using V = simd::Vec;
    V a[12];
    for (int i = 0; i < 12; ++i) a[i] = V::set1(0.001f * (float)i);
    const V m = V::set1(0.999999f), c = V::set1(1e-7f);
    for (int64_t it = 0; it < iters; ++it) {
        for (int i = 0; i < 12; ++i) a[i] = fma(a[i], m, c);
        asm volatile("" ::: "memory");
    }
    V s = V::zero();
    for (int i = 0; i < 12; ++i) s = s + a[i];
    return s.hsum();
}

double measure_fma_peak_gflops(int threads) {
    const int64_t iters = 20'000'000;
    double best = 0;
    volatile double sink = 0;
    for (int rep = 0; rep < 3; ++rep) {
        auto t0 = std::chrono::steady_clock::now();
#pragma omp parallel num_threads(threads) reduction(+ : sink)
        sink += fma_chain(iters);
        double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        double flops = 2.0 * 12 * simd::Vec::W * (double)iters * threads;
        best = std::max(best, flops / s / 1e9);
    }
    return best;
}

double median_ms(const std::function<void()>& fn, int warmup, int reps) {
    for (int i = 0; i < warmup; ++i) fn();
    std::vector<double> t;
    for (int i = 0; i < reps; ++i) {
        auto t0 = std::chrono::steady_clock::now();
        fn();
        t.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    std::sort(t.begin(), t.end());
    return t[t.size() / 2];
}

double peak_rss_mb() {
    struct rusage ru {};
    getrusage(RUSAGE_SELF, &ru);
    return ru.ru_maxrss / 1024.0;
}

}  // namespace p3d::bench
