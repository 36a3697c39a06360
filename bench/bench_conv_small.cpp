// bench_conv_small: the small-cout direct conv (conv2d_small_cout_f32) against the implicit-GEMM
// path (conv2d_implicit_gemm_f32) on the BEVHeight CenterHead output convs: 3x3, stride 1, pad 1,
// cin 64 -> cout 1..8 (1-3 are the head's; 4-8 choose the threshold), at 256x256 and 128x128,
// 1 and 2 threads. Per case: median ms of both, useful GFLOP/s (2*cout*cin*9*OH*OW / time),
// fraction of the measured FMA peak, the speed-up, and whether the outputs are bit-identical.
// Last line: JSON summary.
// Usage: bench_conv_small [--reps 15] [--threads 1,2] [--couts 1,2,...] [--sizes 256,128] [--cin 64]
//                         [--isa avx512|avx2|scalar]
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "bench/common.h"
#include "engine/arena.h"
#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_small.h"
#include "engine/parallel.h"

using namespace p3d;
using namespace p3d::bench;

static std::vector<int> int_list(char* s) {
    std::vector<int> v;
    for (char* t = std::strtok(s, ","); t; t = std::strtok(nullptr, ",")) v.push_back(std::atoi(t));
    return v;
}

int main(int argc, char** argv) {
    int reps = 15, cin = 64;
    KernelIsa isa = KernelIsa::best;
    std::vector<int> threads = {1, 2}, couts = {1, 2, 3, 4, 5, 6, 7, 8}, sizes = {256, 128};
    for (int i = 1; i + 1 < argc; i += 2) {
        std::string a = argv[i];
        if (a == "--reps") reps = std::atoi(argv[i + 1]);
        else if (a == "--cin") cin = std::atoi(argv[i + 1]);
        else if (a == "--threads") threads = int_list(argv[i + 1]);
        else if (a == "--couts") couts = int_list(argv[i + 1]);
        else if (a == "--sizes") sizes = int_list(argv[i + 1]);
        else if (a == "--isa") {
            const std::string v = argv[i + 1];
            isa = v == "avx512" ? KernelIsa::avx512 : v == "avx2" ? KernelIsa::avx2 : KernelIsa::scalar;
            if (!isa_available(isa)) {
                std::fprintf(stderr, "isa %s not in this build\n", v.c_str());
                return 2;
            }
        }
        else {
            std::fprintf(stderr, "unknown option %s\n", argv[i]);
            return 2;
        }
    }
    std::printf("%s\n", machine_line().c_str());
    std::printf("isa %s, small-cout threshold %d%s\n", isa_name(isa), kConv2dSmallCoutThreshold,
                resolve_isa(isa) == resolve_isa(KernelIsa::best) ? "" : " (%peak: of the build's widest ISA)");
    std::vector<double> peak(64, 0.0);
    for (int t : threads) {
        peak[t] = measure_fma_peak_gflops(t);
        std::printf("fma peak %d thread(s): %.1f GFLOP/s\n", t, peak[t]);
    }
    std::printf("%-22s %3s %9s %8s %6s %9s %8s %6s %7s %5s\n", "shape(cin>cout,k,HxW)", "thr", "small_ms", "GFLOP/s",
                "%peak", "gemm_ms", "GFLOP/s", "%peak", "speedup", "exact");
    std::string json = "{\"bench\":\"bench_conv_small\",\"isa\":\"" + std::string(isa_name(isa)) +
                       "\",\"threshold\":" + std::to_string(kConv2dSmallCoutThreshold) + ",\"cases\":[";
    bool first_json = true, all_exact = true;
    Arena arena;
    std::mt19937 rng(1);
    std::uniform_real_distribution<float> ud(-1.f, 1.f);
    for (int hw : sizes)
        for (int cout : couts) {
            Conv2dGeom g;
            g.cin = cin, g.cout = cout, g.kh = g.kw = 3, g.ph = g.pw = 1;
            Conv2dShape s{g, 1, hw, hw};
            std::vector<float> x((size_t)cin * hw * hw), wt((size_t)cout * cin * 9), b(cout);
            for (auto& v : x) v = ud(rng);
            const float ws = std::sqrt(2.f / (cin * 9));
            for (auto& v : wt) v = ud(rng) * ws;
            for (auto& v : b) v = ud(rng) * 0.1f;
            PackedConv pc = conv2d_pack(g, wt.data(), isa, WinoMode::never);
            const size_t ny = (size_t)cout * s.oh() * s.ow();
            Tensor ys = arena.alloc({(int64_t)ny}), yg = arena.alloc({(int64_t)ny});
            const double gflop = 2.0 * cout * cin * 9 * s.oh() * s.ow() / 1e9;
            char shape[64];
            std::snprintf(shape, sizeof shape, "%d>%d,k3,%dx%d", cin, cout, hw, hw);
            for (int t : threads) {
                set_num_threads(t);
                // the head's epilogue: bias, no residual, no activation (logits / regression maps)
                const double ms_s = median_ms(
                    [&] { conv2d_small_cout_f32(s, x.data(), pc, b.data(), nullptr, Act::none, ys.data()); }, 2, reps);
                const double ms_g = median_ms(
                    [&] { conv2d_implicit_gemm_f32(s, x.data(), pc, b.data(), nullptr, Act::none, yg.data(), arena); },
                    1, std::max(3, reps / 3));
                const bool exact = std::memcmp(ys.data(), yg.data(), ny * sizeof(float)) == 0;
                all_exact = all_exact && exact;
                const double gs = gflop / (ms_s / 1e3), gg = gflop / (ms_g / 1e3);
                std::printf("%-22s %3d %9.3f %8.1f %5.1f%% %9.3f %8.1f %5.1f%% %6.1fx %5s\n", shape, t, ms_s, gs,
                            100 * gs / peak[t], ms_g, gg, 100 * gg / peak[t], ms_g / ms_s, exact ? "yes" : "NO");
                std::fflush(stdout);
                char js[512];
                std::snprintf(js, sizeof js,
                              "%s{\"shape\":\"%s\",\"cin\":%d,\"cout\":%d,\"hw\":%d,\"threads\":%d,\"gflop\":%.5f,"
                              "\"small_ms\":%.4f,\"small_gflops\":%.2f,\"small_frac_peak\":%.4f,\"gemm_ms\":%.4f,"
                              "\"gemm_gflops\":%.2f,\"speedup\":%.3f,\"bit_exact\":%s}",
                              first_json ? "" : ",", shape, cin, cout, hw, t, gflop, ms_s, gs, gs / peak[t], ms_g, gg,
                              ms_g / ms_s, exact ? "true" : "false");
                json += js;
                first_json = false;
            }
        }
    json += "],\"peak_gflops\":{";
    for (size_t i = 0; i < threads.size(); ++i)
        json += (i ? ",\"" : "\"") + std::to_string(threads[i]) + "\":" + std::to_string(peak[threads[i]]);
    json += "},\"all_bit_exact\":" + std::string(all_exact ? "true" : "false") + "}";
    std::printf("%s\n", json.c_str());
    return all_exact ? 0 : 1;
}
