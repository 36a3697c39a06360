#include "bench/common.h"

#include <omp.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <mutex>
#include <utility>

#include "engine/arena.h"
#include "engine/check.h"
#include "layers/precision.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/gemm_kernel.h"
#include "engine/kernels/winograd.h"
#include "engine/simd.h"

// GCC 12 false positive on _mm512_undefined_ps inside the intrinsics.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"

namespace p3d::bench {

// The FMA peak probe. Per thread, N independent chains a_i = m * c + a_i (the kernels' accumulate
// form: one vfmadd231ps / FMLA each, no register copies) run in registers only. N is tried over
// a few values (8 to 24, as the register file allows) because the FMAs in flight that saturate
// the pipes (latency x pipes: 8 on Zen 5 and Intel AVX-512 cores, 16 on 4-pipe NEON cores) vary
// by CPU. After each FMA an empty asm with a register operand ("+v": any of the 32 AVX-512
// registers, "+x": the 16 of SSE/AVX2, "+w": the 32 NEON registers) keeps the compiler from
// folding or merging the chains without sending them through memory (a "memory" clobber stored
// every accumulator per step, so the loop measured store throughput, ~1/3 of the peak).
template <class R>
static inline __attribute__((always_inline)) void keep_in_reg(R& r) {
#if defined(__x86_64__) || defined(__i386__)
#if defined(__AVX512F__)
    asm volatile("" : "+v"(r));
#else
    asm volatile("" : "+x"(r));
#endif
#elif defined(__aarch64__)
    asm volatile("" : "+w"(r));
#else
    (void)r;  // no register constraint known: the non-associative FMA chains are not folded anyway
#endif
}

// Vector registers the compiler may give V's accumulators.
template <class V>
static constexpr int vec_regs() {
#if defined(__aarch64__)
    return 32;
#elif defined(__AVX512F__) && defined(__AVX512VL__)
    return 32;
#elif defined(__AVX512F__)
    return V::W == 16 ? 32 : 16;  // ymm/xmm16-31 need AVX512VL
#else
    return 16;
#endif
}

template <class V, int N>
__attribute__((noinline)) static float fma_chains(int64_t iters) {
    const V m = V::set1(0.999999f), c = V::set1(1e-7f);
    // Only constant indices (fold expressions), so the array is split into N registers.
    return [&]<int... I>(std::integer_sequence<int, I...>) {
        V a[N] = {V::set1(0.05f * (I + 1))...};  // distinct starts: no two chains can be merged
        for (int64_t it = 0; it < iters; ++it) ((a[I] = fma(m, c, a[I]), keep_in_reg(a[I].v)), ...);
        return (0.f + ... + a[I].hsum());
    }(std::make_integer_sequence<int, N>{});
}

// Seconds of one block: `threads` threads each run N chains for `iters` steps.
template <class V, int N>
static double fma_block_s(int threads, int64_t iters) {
    static volatile float sink = 0;
    const auto t0 = std::chrono::steady_clock::now();
    float acc = 0;
#pragma omp parallel num_threads(threads) reduction(+ : acc)
    acc += fma_chains<V, N>(iters);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    sink = sink + acc;
    return s;
}

// Blocks are sized from the best FMA rate seen so far to take >= 50 ms at that rate (a preempted
// or slow block only makes later blocks longer). A calibration grows a 12-chain block until it
// takes >= 5 ms; then 12-chain warm-up blocks run until two consecutive ones agree within 2 % (at
// most 6 and ~0.4 s: the clock settles, the other threads leave their idle states); then 2 blocks
// per chain count (the second round only within ~0.7 s). The peak is the best block.
template <class V>
static FmaPeak fma_peak_run(int threads) {
    constexpr int regs = vec_regs<V>();
    struct Cand {
        int n;
        double (*fn)(int, int64_t);
    };
    std::vector<Cand> cands = {{8, &fma_block_s<V, 8>}, {12, &fma_block_s<V, 12>}};
    if constexpr (regs >= 32) {
        cands.push_back({16, &fma_block_s<V, 16>});
        cands.push_back({24, &fma_block_s<V, 24>});
    } else {
        cands.push_back({14, &fma_block_s<V, 14>});  // 14 chains + the 2 constants fill 16 registers
    }
    using clock = std::chrono::steady_clock;
    const auto t_start = clock::now();
    auto elapsed = [&] { return std::chrono::duration<double>(clock::now() - t_start).count(); };
    FmaPeak r;
    for (const Cand& c : cands) r.by_chains.push_back({c.n, 0.0});
    double rate = 0;  // best FMA steps (one per chain per iteration) per second
    // One block of chain count c, `iters` steps (0: sized from `rate`); returns GFLOP/s.
    auto block = [&](const Cand& c, int64_t iters) {
        if (iters == 0) iters = std::max<int64_t>(1, (int64_t)(rate * 0.05 / c.n));
        const double s = c.fn(threads, iters);
        rate = std::max(rate, c.n * (double)iters / s);
        const double gf = 2.0 * c.n * V::W * (double)iters * threads / s / 1e9;
        for (auto& [cn, best] : r.by_chains)
            if (cn == c.n) best = std::max(best, gf);
        if (gf > r.gflops) r.gflops = gf, r.chains = c.n;
        return std::pair<double, double>(gf, s);
    };
    const Cand& c12 = cands[1];
    for (int64_t it = 1 << 12; it < (int64_t(1) << 34); it *= 2)
        if (block(c12, it).second >= 0.005) break;
    double prev = 0;
    for (int w = 0; w < 6 && elapsed() < 0.4; ++w) {
        const double gf = block(c12, 0).first;
        ++r.warmup_blocks;
        if (w > 0 && std::fabs(gf - prev) <= 0.02 * std::max(gf, prev)) break;
        prev = gf;
    }
    for (int round = 0; round < 2 && (round == 0 || elapsed() < 0.7); ++round)
        for (const Cand& c : cands) block(c, 0);
    r.seconds = elapsed();
    return r;
}

static std::string read_line(const std::string& path);
static int count_cpu_list(const std::string& list);
// cpus sharing cpu0's core (sysfs thread_siblings_list); 0 if unknown.
static int threads_per_core() {
    return count_cpu_list(read_line("/sys/devices/system/cpu/cpu0/topology/thread_siblings_list"));
}

const FmaPeak& fma_peak_probe(int threads, KernelIsa isa) {
    static std::mutex mu;
    static std::map<std::pair<int, int>, FmaPeak> cache;
    isa = resolve_isa(isa);
    threads = std::max(threads, 1);
    const FmaPeak* one = threads > 1 ? &fma_peak_probe(1, isa) : nullptr;
    std::lock_guard<std::mutex> lock(mu);
    const auto key = std::make_pair(threads, (int)isa);
    if (auto it = cache.find(key); it != cache.end()) return it->second;
    FmaPeak r;
    gk::dispatch(isa, [&]<class V>() { r = fma_peak_run<V>(threads); });
    r.measured = r.gflops;
    if (one && one->gflops > r.gflops) r.gflops = one->gflops;  // more threads never lower the machine's peak
    if (one && threads_per_core() == 1 && threads <= sysconf(_SC_NPROCESSORS_ONLN)) r.scaled_1t = threads * one->gflops;
    return cache.emplace(key, std::move(r)).first->second;
}

double measure_fma_peak_gflops(int threads, KernelIsa isa) { return fma_peak_probe(threads, isa).gflops; }

std::string FmaPeak::describe() const {
    std::string s;
    char b[64];
    for (const auto& [n, gf] : by_chains) {
        std::snprintf(b, sizeof b, "%s%d:%.1f", s.empty() ? "" : " ", n, gf);
        s += b;
    }
    std::snprintf(b, sizeof b, "; %d warm-up blocks, %.2f s", warmup_blocks, seconds);
    s = "chains " + s + b;
    if (measured < gflops) {
        std::snprintf(b, sizeof b, "; best block %.1f, below the 1-thread figure", measured);
        s += b;
    }
    if (measured < 0.9 * scaled_1t) {
        std::snprintf(b, sizeof b, "; below 90 %% of threads x 1 thread (%.1f): cpus busy?", scaled_1t);
        s += b;
    }
    return s;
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

static std::string read_line(const std::string& path) {
    std::ifstream f(path);
    std::string line;
    std::getline(f, line);
    return line;
}

std::string cpu_model() {
    std::string model, implementer, part;
    std::ifstream f("/proc/cpuinfo");
    for (std::string line; std::getline(f, line);) {
        const size_t colon = line.find(':');
        if (colon == std::string::npos) continue;
        const std::string val = colon + 2 <= line.size() ? line.substr(colon + 2) : "";
        if (line.rfind("model name", 0) == 0 && model.empty()) model = val;
        else if (line.rfind("CPU implementer", 0) == 0 && implementer.empty()) implementer = val;  // aarch64
        else if (line.rfind("CPU part", 0) == 0 && part.empty()) part = val;
    }
    if (!model.empty()) return model;
    if (!implementer.empty()) return "CPU implementer " + implementer + " part " + part;
    return "unknown cpu";
}

// Number of cpus in a sysfs cpu list ("0-1", "0,2", "3"); 0 if empty.
static int count_cpu_list(const std::string& list) {
    int n = 0;
    size_t i = 0;
    while (i < list.size()) {
        size_t j = list.find(',', i);
        if (j == std::string::npos) j = list.size();
        const std::string r = list.substr(i, j - i);
        const size_t dash = r.find('-');
        if (!r.empty()) n += dash == std::string::npos ? 1 : std::atoi(r.c_str() + dash + 1) - std::atoi(r.c_str()) + 1;
        i = j + 1;
    }
    return n;
}

static std::string size_str(long long b) {
    char s[32];
    if (b <= 0) return "?";
    if (b % (1 << 20) == 0) std::snprintf(s, sizeof s, "%lldM", b >> 20);
    else if (b % 1024 == 0) std::snprintf(s, sizeof s, "%lldK", b >> 10);
    else std::snprintf(s, sizeof s, "%lldB", b);
    return s;
}

std::string machine_desc() {
    // Caches of cpu0 (per instance: L1d/L2 per core, L3 per CCX or socket), as the engine reads them.
    const CacheInfo& ci = cache_info();
    const long long l1d = ci.l1d, l2 = ci.l2, l3 = ci.l3;
    const std::string src = std::string(" (") + ci.source + ")";
    // SMT: cpus sharing cpu0's core.
    const std::string sib = read_line("/sys/devices/system/cpu/cpu0/topology/thread_siblings_list");
    const int per_core = threads_per_core();
    std::string smt = "threads/core ?";
    if (per_core == 1) smt = "1 thread/core (no SMT siblings)";
    else if (per_core > 1) smt = std::to_string(per_core) + " threads/core (SMT: cpus " + sib + " share cpu0's core)";
    char buf[512];
    std::snprintf(buf, sizeof buf, "%s, %ld cpus, %s, L1d %s L2 %s L3 %s%s, kernels %s", cpu_model().c_str(),
                  sysconf(_SC_NPROCESSORS_ONLN), smt.c_str(), size_str(l1d).c_str(), size_str(l2).c_str(),
                  size_str(l3).c_str(), src.c_str(), kernel_isa());
    return buf;
}

std::string machine_line() {
    double load[1] = {0};
    getloadavg(load, 1);
    char buf[64];
    std::snprintf(buf, sizeof buf, ", 1-min load %.2f", load[0]);
    return "machine: " + machine_desc() + buf;
}

const char* kernel_isa() { return isa_name(resolve_isa(KernelIsa::best)); }

std::string machine_json_fields() {
    std::string cpu;
    for (char ch : cpu_model())
        if (ch == '"' || ch == '\\') cpu += '\\', cpu += ch;
        else if ((unsigned char)ch >= 0x20) cpu += ch;
    return "\"cpu\":\"" + cpu + "\",\"isa\":\"" + kernel_isa() + "\"";
}

double ConvCase::gflop() const {
    Conv2dShape s{g, 1, h, w};
    return 2.0 * g.cout * (double)(g.cin / g.groups) * g.kh * g.kw * s.oh() * s.ow() / 1e9;
}

double winograd_exec_gflop(const Conv2dShape& s, int tile) {
    const int d = s.g.dh, n = tile + 2;
    const double th = ((s.oh() + d - 1) / d + tile - 1) / tile, tw = ((s.ow() + d - 1) / d + tile - 1) / tile;
    return 2.0 * n * n * s.g.cin * s.g.cout * s.n * d * d * th * tw / 1e9;
}

double ConvCase::exec_gflop(bool exact) const {
    const Conv2dShape s{g, 1, h, w};
    if (exact || !winograd_qualifies(g) || !winograd_pays_channels(g)) return gflop();
    const int tile = winograd_choose_tile(g);
    return winograd_pays(s, tile) ? winograd_exec_gflop(s, tile) : gflop();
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

Precision parse_precision_or_exit(const std::string& v, const char* bench) {
    Precision p;
    if (v == "fp32") p = Precision::fp32;
    else if (v == "bf16") p = Precision::bf16;
    else if (v == "fp16") p = Precision::fp16;
    else if (v == "fp16fma") p = Precision::fp16fma;
    else {
        std::fprintf(stderr, "%s: --precision '%s': expected fp32, bf16, fp16 or fp16fma\n", bench, v.c_str());
        std::exit(2);
    }
    try {
        check_precision(p);
    } catch (const UnsupportedError& e) {
        std::fprintf(stderr, "%s: %s\n", bench, e.what());
        std::exit(4);
    }
    return p;
}

bool parse_wino_weights(const std::string& v, WinoWeights& out) {
    if (v == "per-call") out = WinoWeights::per_call;
    else if (v == "stored") out = WinoWeights::stored;
    else return false;
    return true;
}

void write_f32(const std::string& path, const Tensor& t) {
    FILE* f = std::fopen(path.c_str(), "wb");
    const size_t n = (size_t)t.numel();
    const bool ok = f && std::fwrite(t.data(), sizeof(float), n, f) == n;
    if (!f || std::fclose(f) != 0 || !ok) {
        std::fprintf(stderr, "%s: cannot write %zu floats\n", path.c_str(), n);
        std::exit(1);
    }
}

std::string source_root() {
    if (const char* sd = std::getenv("P3D_SOURCE_DIR"); sd && *sd) return sd;
    return P3D_BENCH_SOURCE_DIR;  // the checkout CMake configured (bench/CMakeLists.txt)
}

std::string reference_python() { return "PYTHONPATH='" + source_root() + "/reference' /usr/bin/python3"; }

}  // namespace p3d::bench
