#include "bench/common.h"

#include <omp.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <cstdio>
#include <fstream>
#include <map>

#include "engine/arena.h"
#include "engine/simd.h"

// GCC 12 false positive on _mm512_undefined_ps inside the intrinsics.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"

namespace p3d::bench {

// 12 independent FMA chains per thread hide the FMA latency (4 cycles) on two FMA pipes. The
// empty asm with a "+x" (register) operand per accumulator stops the compiler from folding the
// loop without forcing the accumulators through memory (the old "memory" clobber stored all 12
// vectors every iteration, so the loop measured store/load throughput, ~1/3 of peak).
template <class V>
static double fma_chain(int64_t iters) {
    const V m = V::set1(0.999999f), c = V::set1(1e-7f);
    V a0 = V::set1(0.f), a1 = V::set1(.1f), a2 = V::set1(.2f), a3 = V::set1(.3f), a4 = V::set1(.4f),
      a5 = V::set1(.5f), a6 = V::set1(.6f), a7 = V::set1(.7f), a8 = V::set1(.8f), a9 = V::set1(.9f),
      a10 = V::set1(1.f), a11 = V::set1(1.1f);
#define P3D_FMA_STEP(r)      \
    r = fma(r, m, c);        \
    asm volatile("" : "+x"(r.v));
    for (int64_t it = 0; it < iters; ++it) {
        P3D_FMA_STEP(a0) P3D_FMA_STEP(a1) P3D_FMA_STEP(a2) P3D_FMA_STEP(a3) P3D_FMA_STEP(a4) P3D_FMA_STEP(a5)
        P3D_FMA_STEP(a6) P3D_FMA_STEP(a7) P3D_FMA_STEP(a8) P3D_FMA_STEP(a9) P3D_FMA_STEP(a10) P3D_FMA_STEP(a11)
    }
#undef P3D_FMA_STEP
    V s = ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7)) + ((a8 + a9) + (a10 + a11));
    return s.hsum();
}

template <class V>
static double fma_peak(int threads) {
    const int64_t iters = 20'000'000;
    double best = 0;
    volatile double sink = 0;
    for (int rep = 0; rep < 3; ++rep) {
        auto t0 = std::chrono::steady_clock::now();
        double acc = 0;
#pragma omp parallel num_threads(threads) reduction(+ : acc)
        acc += fma_chain<V>(iters);
        sink = sink + acc;
        double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        double flops = 2.0 * 12 * V::W * (double)iters * threads;
        best = std::max(best, flops / s / 1e9);
    }
    return best;
}

double measure_fma_peak_gflops(int threads, KernelIsa isa) {
    double r = 0;
    gk::dispatch(resolve_isa(isa), [&]<class V>() { r = fma_peak<V>(threads); });
    return r;
}

static volatile double g_mem_sink = 0;  // keeps the read pass's sums alive

MemBw measure_mem_bandwidth(int threads) {
    using V = simd::Vec;
    const int64_t n = int64_t(64) << 20;  // floats: 256 MB, far beyond the caches
    Arena arena;
    Tensor buf = arena.alloc({n});
    float* p = buf.data();
    auto pass = [&](bool write) {
        auto t0 = std::chrono::steady_clock::now();
        double sum = 0;
#pragma omp parallel num_threads(threads) reduction(+ : sum)
        {
            const int nt = omp_get_num_threads(), t = omp_get_thread_num();
            const int64_t lo = n / V::W * t / nt * V::W, hi = n / V::W * (t + 1) / nt * V::W;
            if (write) {
                const V one = V::set1(1.f);
                for (int64_t i = lo; i < hi; i += V::W) one.store(p + i);
            } else {
                V a0 = V::zero(), a1 = V::zero(), a2 = V::zero(), a3 = V::zero();
                int64_t i = lo;
                for (; i + 4 * V::W <= hi; i += 4 * V::W) {
                    a0 = a0 + V::load(p + i), a1 = a1 + V::load(p + i + V::W);
                    a2 = a2 + V::load(p + i + 2 * V::W), a3 = a3 + V::load(p + i + 3 * V::W);
                }
                for (; i < hi; i += V::W) a0 = a0 + V::load(p + i);
                sum += ((a0 + a1) + (a2 + a3)).hsum();
            }
        }
        g_mem_sink = g_mem_sink + sum;
        return (double)n * 4 / std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / 1e9;
    };
    pass(true);  // first touch: the page faults are not part of either figure
    MemBw bw;
    for (int rep = 0; rep < 3; ++rep) {
        bw.write = std::max(bw.write, pass(true));
        bw.read = std::max(bw.read, pass(false));
    }
    return bw;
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

std::string machine_line() {
    std::string model = "unknown cpu";
    std::ifstream f("/proc/cpuinfo");
    for (std::string line; std::getline(f, line);)
        if (line.rfind("model name", 0) == 0) {
            model = line.substr(line.find(':') + 2);
            break;
        }
    double load[1] = {0};
    getloadavg(load, 1);
    char buf[256];
    std::snprintf(buf, sizeof buf, "machine: %s, %ld cpus, isa %s, 1-min load %.2f", model.c_str(),
                  sysconf(_SC_NPROCESSORS_ONLN), simd::kIsa, load[0]);
    return buf;
}

double ConvCase::gflop() const {
    Conv2dShape s{g, 1, h, w};
    return 2.0 * g.cout * (double)(g.cin / g.groups) * g.kh * g.kw * s.oh() * s.ow() / 1e9;
}

static Conv2dGeom conv(int cin, int cout, int k, int s) {
    Conv2dGeom g;
    g.cin = cin, g.cout = cout, g.kh = g.kw = k, g.sh = g.sw = s, g.ph = g.pw = k / 2;
    return g;
}

std::vector<ConvCase> resnet_conv_cases(int depth, int h, int w) {
    const bool bottleneck = depth >= 50;
    const std::map<int, std::vector<int>> blocks = {
        {18, {2, 2, 2, 2}}, {34, {3, 4, 6, 3}}, {50, {3, 4, 6, 3}}, {101, {3, 4, 23, 3}}, {152, {3, 8, 36, 3}}};
    std::vector<ConvCase> out;
    auto add = [&](const std::string& name, Conv2dGeom g, int ih, int iw) {
        for (auto& c : out)
            if (c.g.cin == g.cin && c.g.cout == g.cout && c.g.kh == g.kh && c.g.sh == g.sh && c.h == ih && c.w == iw) {
                ++c.count;
                return;
            }
        out.push_back({name, g, ih, iw, 1});
    };
    auto half = [](int v) { return (v - 1) / 2 + 1; };  // k3/k7/k1 s2 with pad k/2
    add("stem7x7s2", conv(3, 64, 7, 2), h, w);
    int ch = half(h), cw = half(w);
    ch = half(ch), cw = half(cw);  // maxpool 3x3 s2 p1
    int in = 64;
    for (int st = 0; st < 4; ++st) {
        const int width = 64 << st, outc = bottleneck ? width * 4 : width;
        for (int b = 0; b < blocks.at(depth)[st]; ++b) {
            const int s = (b == 0 && st > 0) ? 2 : 1;
            const int oh = s == 2 ? half(ch) : ch, ow = s == 2 ? half(cw) : cw;
            const std::string p = std::string("l").append(std::to_string(st + 1)).append(b == 0 ? "b0" : "bN");
            if (bottleneck) {
                add(p + ".conv1_1x1", conv(in, width, 1, 1), ch, cw);
                add(p + ".conv2_3x3" + (s == 2 ? "s2" : ""), conv(width, width, 3, s), ch, cw);
                add(p + ".conv3_1x1", conv(width, outc, 1, 1), oh, ow);
            } else {
                add(p + ".conv1_3x3" + (s == 2 ? "s2" : ""), conv(in, width, 3, s), ch, cw);
                add(p + ".conv2_3x3", conv(width, width, 3, 1), oh, ow);
            }
            if (b == 0 && (s != 1 || in != outc)) add(p + ".down_1x1" + (s == 2 ? "s2" : ""), conv(in, outc, 1, s), ch, cw);
            in = outc;
            ch = oh, cw = ow;
        }
    }
    return out;
}

bool parse_wino_weights(const std::string& v, WinoWeights& out) {
    if (v == "per-call") out = WinoWeights::per_call;
    else if (v == "stored") out = WinoWeights::stored;
    else return false;
    return true;
}

std::string source_root() {
    if (const char* sd = std::getenv("P3D_SOURCE_DIR"); sd && *sd) return sd;
    return P3D_BENCH_SOURCE_DIR;  // the checkout CMake configured (bench/CMakeLists.txt)
}

std::string reference_python() { return "PYTHONPATH='" + source_root() + "/reference' /usr/bin/python3"; }

}  // namespace p3d::bench
