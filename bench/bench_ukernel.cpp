// bench_ukernel: the GEMM micro-kernel alone (gemm_kernel.h's full MR x NR tile, packed A and B
// panels), to separate what the kernel can do from what a conv loses to data movement. Per case
// the kernel runs over mpan A panels x npan B panels (A panel outer, as macro_tile's default
// order), one K-block of kc, each tile's C stored once (first and last block, bias + ReLU, as a
// one-block conv epilogue). The B panels are sized to sit in L1 (one panel), in L2 (~512 KB) or
// beyond it (~4 MB); each thread has its own buffers. Per case: median ms of a pass of ~2 GFLOP
// per thread, GFLOP/s, fraction of the FMA peak measured with that ISA's vectors. Last line: JSON
// summary.
// Usage: bench_ukernel [--reps 7] [--threads 1,2] [--isa avx512|avx2|scalar] [--precision bf16]
// (--precision bf16: also the bf16 kernel, gemm_bf16.h, on the same grid; %peak of twice the
// AVX-512 FMA peak)
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "bench/common.h"
#include "engine/arena.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/gemm_kernel.h"
#include "engine/parallel.h"

using namespace p3d;
using namespace p3d::bench;

namespace {

std::vector<int> int_list(char* s) {
    std::vector<int> v;
    for (char* t = std::strtok(s, ","); t; t = std::strtok(nullptr, ",")) v.push_back(std::atoi(t));
    return v;
}

struct Case {
    const char* where;  // where the B panels live
    int kc, mpan, npan;
};

struct Result {
    double ms = 0, gflops = 0;
};

// Times `passes` sweeps of every (A panel m, B panel p) tile on each thread: tile(t, m, p, e) runs
// one kernel call on thread t's buffers with the epilogue e (bias per row + ReLU).
template <class Tile>
Result time_grid(const Case& c, int threads, int reps, int passes, double flop_pass, const float* bias, Tile&& tile) {
    set_num_threads(threads);
    auto pass = [&] {
        parallel_for(threads, [&](int64_t t) {
            gk::Epi e;
            e.bias_m = bias;
            e.act = Act::relu;
            for (int r = 0; r < passes; ++r)
                for (int m = 0; m < c.mpan; ++m)
                    for (int p = 0; p < c.npan; ++p) tile(t, m, p, e);
        });
    };
    Result res;
    res.ms = median_ms(pass, 1, reps);
    res.gflops = flop_pass * passes * threads / (res.ms * 1e6);
    return res;
}

// One pass: every (A panel, B panel) tile of every thread's buffers, `passes` times.
template <class V>
Result run_case(const Case& c, int threads, int reps, Arena& arena) {
    constexpr int MR = gk::Cfg<V>::MR, NR = gk::Cfg<V>::NV * V::W;
    const int64_t afl = (int64_t)c.mpan * c.kc * MR, bfl = (int64_t)c.npan * c.kc * NR;
    const int64_t ldc = (int64_t)c.npan * NR, cfl = (int64_t)c.mpan * MR * ldc;
    const double flop_pass = 2.0 * MR * NR * c.kc * c.mpan * c.npan;
    const int passes = std::max(1, (int)(2e9 / flop_pass));
    Tensor buf = arena.alloc({threads * (afl + bfl + cfl + (int64_t)MR)});
    float* base = buf.data();
    for (int64_t i = 0; i < buf.numel(); ++i) base[i] = (float)((i * 7919) % 1000) * 1e-3f - 0.5f;
    float* bias = base + threads * (afl + bfl + cfl);
    const auto fn = gk::ukernels<V>()[MR - 1];
    return time_grid(c, threads, reps, passes, flop_pass, bias, [&](int64_t t, int m, int p, const gk::Epi& e) {
        float* const mine = base + t * (afl + bfl + cfl);  // this thread's A, B and C
        fn(c.kc, mine + (int64_t)m * c.kc * MR, 0, mine + afl + (int64_t)p * c.kc * NR, NR, nullptr,
           mine + afl + bfl + (int64_t)m * MR * ldc + (int64_t)p * NR, ldc, NR, true, true, e, 0, 0, nullptr);
    });
}

// The bf16 kernel (gemm_bf16.h gkb::ukernel, 14 x 32, A and B as bf16 pairs) over the same grid:
// A panels row-major pairs (lda = kc/2), B panels [kc/2][32] pairs.
Result run_case_bf16(const Case& c, int threads, int reps, Arena& arena) {
    constexpr int MR = gkb::MR, NR = gkb::NR;
    const int kp = c.kc / 2;
    const int64_t afl = (int64_t)c.mpan * MR * kp, bfl = (int64_t)c.npan * kp * NR;
    const int64_t ldc = (int64_t)c.npan * NR, cfl = (int64_t)c.mpan * MR * ldc;
    const double flop_pass = 2.0 * MR * NR * c.kc * c.mpan * c.npan;
    const int passes = std::max(1, (int)(2e9 / flop_pass));
    Tensor buf = arena.alloc({threads * (afl + bfl + cfl + (int64_t)MR)});  // 32-bit words
    uint32_t* words = reinterpret_cast<uint32_t*>(buf.data());
    for (int64_t i = 0; i < buf.numel(); ++i) {
        const float lo = (float)((i * 7919) % 1000) * 1e-3f - 0.5f, hi = (float)((i * 104729) % 1000) * 1e-3f - 0.5f;
        words[i] = (uint32_t)bf16_bits(lo) | ((uint32_t)bf16_bits(hi) << 16);
    }
    float* bias = buf.data() + threads * (afl + bfl + cfl);
    for (int i = 0; i < MR; ++i) bias[i] = 0.01f * (float)i;
    return time_grid(c, threads, reps, passes, flop_pass, bias, [&](int64_t t, int m, int p, const gk::Epi& e) {
        uint32_t* const mine = words + t * (afl + bfl + cfl);
        gkb::ukernel(MR, kp, mine + (int64_t)m * MR * kp, kp, mine + afl + (int64_t)p * kp * NR,
                     reinterpret_cast<float*>(mine + afl + bfl) + (int64_t)m * MR * ldc + (int64_t)p * NR, ldc, NR, true,
                     true, e, 0, 0);
    });
}

}  // namespace

int main(int argc, char** argv) {
    int reps = 7;
    std::vector<int> threads = {1, 2};
    std::vector<KernelIsa> isas;
    bool bf16 = false;  // --precision bf16: the bf16 kernel's cases too (needs AVX512-BF16)
    for (int i = 1; i < argc; i += 2) {
        const std::string a = argv[i];
        if (i + 1 >= argc) {
            std::fprintf(stderr, "%s: missing value\n", a.c_str());
            return 2;
        }
        if (a == "--reps") {
            reps = std::atoi(argv[i + 1]);
            if (reps < 1 || reps > 1000) {
                std::fprintf(stderr, "--reps: must be 1..1000\n");
                return 2;
            }
        } else if (a == "--threads") {
            threads = int_list(argv[i + 1]);
            for (int t : threads)
                if (t < 1 || t > 64) {
                    std::fprintf(stderr, "--threads: each count must be 1..64\n");
                    return 2;
                }
            if (threads.empty()) {
                std::fprintf(stderr, "--threads: empty list\n");
                return 2;
            }
        } else if (a == "--precision") {
            const std::string v = argv[i + 1];
            if (v != "fp32" && v != "bf16") {
                std::fprintf(stderr, "--precision: fp32 or bf16\n");
                return 2;
            }
            bf16 = v == "bf16";
            if (bf16 && !gemm_bf16_available()) {
                std::fprintf(stderr, "--precision bf16: needs AVX512-BF16 and the AVX-512 kernels\n");
                return 4;
            }
        } else if (a == "--isa") {
            const std::string v = argv[i + 1];
            const KernelIsa k = v == "avx512" ? KernelIsa::avx512 : v == "avx2" ? KernelIsa::avx2 : KernelIsa::scalar;
            if ((v != "avx512" && v != "avx2" && v != "scalar") || !isa_available(k)) {
                std::fprintf(stderr, "--isa %s: not in this build or not supported by this CPU\n", v.c_str());
                return 2;
            }
            isas.push_back(k);
        } else {
            std::fprintf(stderr, "unknown option %s\n", a.c_str());
            return 2;
        }
    }
    if (isas.empty())
        for (KernelIsa k : {KernelIsa::avx512, KernelIsa::avx2})
            if (isa_available(k)) isas.push_back(k);
    if (isas.empty()) isas.push_back(KernelIsa::scalar);
    std::printf("%s\n", machine_line().c_str());
    std::vector<std::vector<double>> peak(isas.size(), std::vector<double>(65, 0.0));  // [isa][threads]
    for (size_t i = 0; i < isas.size(); ++i)
        for (int t : threads) {
            peak[i][t] = measure_fma_peak_gflops(t, isas[i]);
            std::printf("fma peak %s, %d thread(s): %.1f GFLOP/s (%s)\n", isa_name(isas[i]), t, peak[i][t],
                        fma_peak_probe(t, isas[i]).describe().c_str());
        }
    std::printf("%-7s %-6s %4s %-5s %8s %5s %3s %9s %8s %6s\n", "isa", "tile", "kc", "B_in", "B_KB", "mpan", "thr",
                "median_ms", "GFLOP/s", "%peak");
    std::string json = "{\"bench\":\"bench_ukernel\"," + machine_json_fields() + ",\"cases\":[";
    bool first = true;
    Arena arena;
    for (size_t ii = 0; ii < isas.size(); ++ii) {
        const KernelIsa isa = isas[ii];
        gk::dispatch(resolve_isa(isa), [&]<class V>() {
            constexpr int MR = gk::Cfg<V>::MR, NR = gk::Cfg<V>::NV * V::W;
            std::vector<Case> cases;
            for (int kc : {64, 256, 512}) {
                const int64_t panel = (int64_t)kc * NR * 4;
                cases.push_back({"L1", kc, 1, 1});
                cases.push_back({"L2", kc, 4, (int)std::max<int64_t>(1, (512 << 10) / panel)});
                cases.push_back({"L3+", kc, 4, (int)std::max<int64_t>(1, (4 << 20) / panel)});
            }
            for (const Case& c : cases)
                for (int t : threads) {
                    const Result r = run_case<V>(c, t, reps, arena);
                    const double bkb = (double)c.npan * c.kc * NR * 4 / 1024;
                    char tile[16];
                    std::snprintf(tile, sizeof tile, "%dx%d", MR, NR);
                    std::printf("%-7s %-6s %4d %-5s %8.0f %5d %3d %9.3f %8.1f %5.1f%%\n", isa_name(isa), tile, c.kc, c.where,
                                bkb, c.mpan, t, r.ms, r.gflops, 100 * r.gflops / peak[ii][t]);
                    std::fflush(stdout);
                    char js[320];
                    std::snprintf(js, sizeof js,
                                  "%s{\"isa\":\"%s\",\"tile\":\"%s\",\"kc\":%d,\"b_in\":\"%s\",\"b_kb\":%.0f,\"threads\":%d,"
                                  "\"ms\":%.4f,\"gflops\":%.2f,\"frac_peak\":%.4f}",
                                  first ? "" : ",", isa_name(isa), tile, c.kc, c.where, bkb, t, r.ms, r.gflops,
                                  r.gflops / peak[ii][t]);
                    json += js;
                    first = false;
                }
        });
    }
    if (bf16) {  // %peak against twice the AVX-512 FMA peak (VDPBF16PS: 2 multiply-adds per fp32 lane)
        std::vector<double> bpk(65, 0.0);
        for (int t : threads) bpk[t] = 2 * measure_fma_peak_gflops(t, KernelIsa::avx512);
        for (int kc : {64, 256, 512}) {
            const int64_t panel = (int64_t)kc / 2 * gkb::NR * 4;
            const Case cases[3] = {{"L1", kc, 1, 1},
                                   {"L2", kc, 4, (int)std::max<int64_t>(1, (512 << 10) / panel)},
                                   {"L3+", kc, 4, (int)std::max<int64_t>(1, (4 << 20) / panel)}};
            for (const Case& c : cases)
                for (int t : threads) {
                    const double pk = bpk[t];
                    const Result r = run_case_bf16(c, t, reps, arena);
                    const double bkb = (double)c.npan * panel / 1024;
                    std::printf("%-7s %-6s %4d %-5s %8.0f %5d %3d %9.3f %8.1f %5.1f%%\n", "bf16", "14x32", c.kc, c.where, bkb,
                                c.mpan, t, r.ms, r.gflops, 100 * r.gflops / pk);
                    std::fflush(stdout);
                    char js[320];
                    std::snprintf(js, sizeof js,
                                  "%s{\"isa\":\"bf16\",\"tile\":\"14x32\",\"kc\":%d,\"b_in\":\"%s\",\"b_kb\":%.0f,\"threads\":%d,"
                                  "\"ms\":%.4f,\"gflops\":%.2f,\"frac_bf16_peak\":%.4f}",
                                  first ? "" : ",", c.kc, c.where, bkb, t, r.ms, r.gflops, r.gflops / pk);
                    json += js;
                    first = false;
                }
        }
    }
    json += "],\"peak_gflops\":{";
    for (size_t ii = 0; ii < isas.size(); ++ii) {
        json += std::string(ii ? "," : "") + "\"" + isa_name(isas[ii]) + "\":{";
        for (size_t i = 0; i < threads.size(); ++i)
            json += (i ? ",\"" : "\"") + std::to_string(threads[i]) + "\":" + std::to_string(peak[ii][threads[i]]);
        json += "}";
    }
    json += "}}";
    std::printf("%s\n", json.c_str());
    return 0;
}
