// bench_layers: the machine's FMA peak, then every distinct conv shape of ResNet-101 at 864x1536
// (stem, each stage's 1x1 and 3x3, the downsample 1x1s): direct (implicit GEMM, as --exact runs
// it) and Winograd where it applies (the tile the pack chose: wino63 = F(6x6,3x3), wino43 =
// F(4x4,3x3)), with U stored at load and with U built per call (`+pc`, the engine's default,
// engine/pack_options.h), 1 and 2 threads. Per case: median ms, GFLOP/s = direct-conv FLOPs / time
// (for Winograd an effective, direct-FLOP-equivalent rate, marked `*`: it executes 2-5x fewer
// FLOPs, so this figure may exceed the FMA peak), exec GF/s = FLOPs executed / time (Winograd: its
// N^2 GEMMs, 2 N^2 cin cout tiles; the transforms are not counted), %peak = exec GF/s / the
// measured FMA peak (<= 100 %); Winograd's max error vs the direct output. Last line: JSON summary.
// Memory roofline: the machine's read and write bandwidth are measured too; per direct case
// mem_ms = (input + weights) / read_bw + output / write_bw, the time just to move the conv's
// operands once. roof% = the %peak bound if that traffic hid fully under the FMAs
// (min(1, flop_ms / mem_ms)); serial% = the bound if none of it overlapped (flop_ms /
// (flop_ms + mem_ms)). A conv whose serial% is low needs most of its traffic hidden to reach a
// high %peak; these are the 64- and 128-channel convs on the large maps.
// Usage: bench_layers --peak-only | [--depth 101] [--h 864] [--w 1536] [--reps 5] [--threads 1,2]
//                     [--only SUBSTR] (run only the cases whose name contains SUBSTR)
//                     [--precision bf16] (also a `bf16` row for every conv --precision bf16 packs as bf16:
//                     %peak of twice the FMA peak, err vs the direct fp32 output)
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
#include "engine/kernels/gemm_bf16.h"
#include "engine/parallel.h"

using namespace p3d;
using namespace p3d::bench;

int main(int argc, char** argv) {
    int depth = 101, H = 864, W = 1536, reps = 5;
    std::vector<int> threads = {1, 2};
    std::string only;
    bool with_bf16 = false;  // --precision bf16: also each bf16-packed conv as --precision bf16 runs it
    if (argc == 2 && std::string(argv[1]) == "--peak-only") {  // bench/compare's peak line
        const double p1 = measure_fma_peak_gflops(1), p2 = measure_fma_peak_gflops(2);
        std::printf("{%s,\"peak_gflops\":{\"1\":%.1f,\"2\":%.1f}}\n", machine_json_fields().c_str(), p1, p2);
        return 0;
    }
    for (int i = 1; i + 1 < argc; i += 2) {
        std::string a = argv[i];
        if (a == "--depth") depth = std::atoi(argv[i + 1]);
        else if (a == "--h") H = std::atoi(argv[i + 1]);
        else if (a == "--w") W = std::atoi(argv[i + 1]);
        else if (a == "--reps") reps = std::atoi(argv[i + 1]);
        else if (a == "--only") only = argv[i + 1];
        else if (a == "--precision") {
            const std::string v = argv[i + 1];
            if (v != "fp32" && v != "bf16") {
                std::fprintf(stderr, "bench_layers: --precision must be fp32 or bf16\n");
                return 2;
            }
            with_bf16 = v == "bf16";
        }
        else if (a == "--threads") {
            threads.clear();
            for (char* t = std::strtok(argv[i + 1], ","); t; t = std::strtok(nullptr, ",")) threads.push_back(std::atoi(t));
        } else {
            std::fprintf(stderr, "unknown option %s\n", argv[i]);
            return 2;
        }
    }
    if (with_bf16 && !gemm_bf16_available()) {
        std::fprintf(stderr, "bench_layers: --precision bf16 needs AVX512-BF16 and the AVX-512 kernels\n");
        return 4;
    }
    std::printf("%s\n", machine_line().c_str());
    double peak[8] = {0};
    MemBw bw[8];
    for (int t : threads) {
        if (t < 1 || t > 7) {
            std::fprintf(stderr, "--threads: each count must be 1..7\n");
            return 2;
        }
        peak[t] = measure_fma_peak_gflops(t);
        bw[t] = measure_mem_bandwidth(t);
        std::printf("fma peak %d thread(s): %.1f GFLOP/s (%s); memory read %.1f GB/s, write %.1f GB/s\n", t,
                    peak[t], fma_peak_probe(t).describe().c_str(), bw[t].read, bw[t].write);
    }
    const auto cases = resnet_conv_cases(depth, H, W);
    std::printf("%-22s %-26s %4s %7s %3s %-9s %9s %9s %8s %6s %9s %7s %6s %7s\n", "case", "shape(cin>cout,k,s,HxW)",
                "cnt", "GFLOP", "thr", "algo", "median_ms", "GFLOP/s", "execGF/s", "%peak", "wino_err", "mem_ms",
                "roof%", "serial%");
    std::string json = "{\"bench\":\"bench_layers\"," + machine_json_fields() + ",\"depth\":" + std::to_string(depth) +
                       ",\"h\":" + std::to_string(H) + ",\"w\":" + std::to_string(W) + ",\"cases\":[";
    double net_ms[8][3] = {{0}};
    double net_bf16[8] = {0};  // --bf16: the network's convs as --precision bf16 runs them  // [threads][0 direct only, 1 auto choice (U stored), 2 auto (U per call)]
    bool first_json = true;
    Arena arena;
    std::mt19937 rng(1);
    std::uniform_real_distribution<float> ud(-1.f, 1.f);
    for (const ConvCase& c : cases) {
        if (!only.empty() && c.name.find(only) == std::string::npos) continue;
        Conv2dShape s{c.g, 1, c.h, c.w};
        // The input lives in the arena, as activations do in the network (huge pages where the
        // kernel grants them: a 4 KB-page input costs the in-place B reads a TLB miss per row).
        Tensor xt = arena.alloc({(int64_t)c.g.cin * c.h * c.w});
        std::vector<float> wt((size_t)c.g.cout * c.g.cin * c.g.kh * c.g.kw), b(c.g.cout);
        for (int64_t i = 0; i < xt.numel(); ++i) xt.data()[i] = ud(rng);
        const Tensor& x = xt;
        // He-style scale so outputs stay O(1), like a trained net's activations
        const float ws = std::sqrt(2.f / (c.g.cin * c.g.kh * c.g.kw));
        for (auto& v : wt) v = ud(rng) * ws;
        for (auto& v : b) v = ud(rng) * 0.1f;
        PackedConv pc = conv2d_pack(c.g, wt.data(), KernelIsa::best, WinoMode::auto_);
        PackedConv pcc = conv2d_pack(c.g, wt.data(), KernelIsa::best, WinoMode::auto_, WinoWeights::per_call);
        PackedConv pb;  // --bf16: as --precision bf16 packs it (pb.bf16 false: it stays fp32)
        if (with_bf16) pb = conv2d_pack(c.g, wt.data(), KernelIsa::best, WinoMode::auto_, WinoWeights::per_call, 0, Precision::bf16);
        const size_t ny = (size_t)c.g.cout * s.oh() * s.ow();
        Tensor yd = arena.alloc({(int64_t)ny}), yw = arena.alloc({(int64_t)ny});
        const bool can_wino = pc.wino.defined();
        const bool auto_wino = conv2d_uses_winograd(s, pc, false);
        double werr = -1;
        char shape[64];
        std::snprintf(shape, sizeof shape, "%d>%d,k%d,s%d,%dx%d", c.g.cin, c.g.cout, c.g.kh, c.g.sh, c.h, c.w);
        for (int t : threads) {
            set_num_threads(t);
            double pick_ms = 0;  // the default's choice (auto, U per call): what bf16 runs for the others
            for (int algo = 0; algo < (can_wino ? 3 : 1); ++algo) {  // direct, U stored, U per call
                float* y = algo ? yw.data() : yd.data();
                PackedConv& p = algo == 2 ? pcc : pc;
                const WinoMode saved = p.wino_mode;
                p.wino_mode = algo ? WinoMode::always : WinoMode::never;
                double ms = median_ms([&] { conv2d_nchw_f32(s, x.data(), p, b.data(), nullptr, Act::relu, y, arena, algo == 0); },
                                      1, reps);
                p.wino_mode = saved;
                if (algo) {  // each Winograd variant against the direct output
                    double e = 0, m = 1e-30;
                    for (size_t i = 0; i < ny; ++i) {
                        e = std::max(e, (double)std::fabs(yw.data()[i] - yd.data()[i]));
                        m = std::max(m, (double)std::fabs(yd.data()[i]));
                    }
                    werr = e / m;
                }
                const double gf = c.gflop() / (ms / 1e3);  // direct-FLOP-equivalent for Winograd
                const double xgflop = algo ? winograd_exec_gflop(s, p.wino_tile) : c.gflop();
                const double xgf = xgflop / (ms / 1e3);
                net_ms[t][0] += algo == 0 ? ms * c.count : 0;
                if (algo != 2 && (algo == 1) == auto_wino) net_ms[t][1] += ms * c.count;
                if (algo != 1 && (algo == 2) == auto_wino) net_ms[t][2] += ms * c.count, pick_ms = ms;
                char err[32] = "-";
                if (algo) std::snprintf(err, sizeof err, "%.2e", werr);
                const std::string aname = algo == 0 ? "direct" : std::string(p.wino_tile == 6 ? "wino63" : "wino43") + (algo == 2 ? "+pc" : "");
                const double in_b = 4.0 * c.g.cin * c.h * c.w + 4.0 * c.g.cout * (c.g.cin / c.g.groups) * c.g.kh * c.g.kw;
                const double mem_ms = in_b / bw[t].read / 1e6 + 4.0 * (double)ny / bw[t].write / 1e6;
                const double flop_ms = c.gflop() / peak[t] * 1e3;
                char roof[64] = "      -      -       -";
                if (algo == 0)
                    std::snprintf(roof, sizeof roof, "%7.3f %5.1f%% %6.1f%%", mem_ms, 100 * std::min(1.0, flop_ms / mem_ms),
                                  100 * flop_ms / (flop_ms + mem_ms));
                std::printf("%-22s %-26s %4d %7.3f %3d %-9s %9.3f %8.1f%s %8.1f %5.1f%% %9s %s\n", c.name.c_str(), shape,
                            c.count, c.gflop(), t, aname.c_str(), ms, gf, algo ? "*" : " ", xgf, 100 * xgf / peak[t],
                            err, roof);
                std::fflush(stdout);
                char js[512];
                std::snprintf(js, sizeof js,
                              "%s{\"name\":\"%s\",\"shape\":\"%s\",\"count\":%d,\"gflop\":%.4f,\"threads\":%d,"
                              "\"algo\":\"%s\",\"ms\":%.4f,\"gflops\":%.2f,\"exec_gflop\":%.4f,\"exec_gflops\":%.2f,"
                              "\"frac_peak\":%.4f,\"mem_floor_ms\":%.4f%s}",
                              first_json ? "" : ",", c.name.c_str(), shape, c.count, c.gflop(), t,
                              aname.c_str(), ms, gf, xgflop, xgf, xgf / peak[t], mem_ms,
                              algo ? (",\"wino_rel_err\":" + std::to_string(werr)).c_str() : "");
                json += js;
                first_json = false;
            }
            // --precision bf16's kernel for the convs it packs as bf16 (neither Winograd nor
            // small-cout): %peak against twice the fp32 FMA peak (VDPBF16PS: 2 multiply-adds per
            // fp32 lane); err: max |bf16 - direct fp32| / max |direct|.
            if (pb.bf16) {
                double ms = median_ms([&] { conv2d_nchw_f32(s, x.data(), pb, b.data(), nullptr, Act::relu, yw.data(), arena, true); },
                                      1, reps);
                double e = 0, m = 1e-30;
                for (size_t i = 0; i < ny; ++i) {
                    e = std::max(e, (double)std::fabs(yw.data()[i] - yd.data()[i]));
                    m = std::max(m, (double)std::fabs(yd.data()[i]));
                }
                const double gf = c.gflop() / (ms / 1e3);
                std::printf("%-22s %-26s %4d %7.3f %3d %-9s %9.3f %8.1f  %8.1f %5.1f%% %9.2e\n", c.name.c_str(), shape, c.count,
                            c.gflop(), t, "bf16", ms, gf, gf, 100 * gf / (2 * peak[t]), e / m);
                std::fflush(stdout);
                net_bf16[t] += ms * c.count;
                char js[320];
                std::snprintf(js, sizeof js,
                              ",{\"name\":\"%s\",\"shape\":\"%s\",\"count\":%d,\"gflop\":%.4f,\"threads\":%d,"
                              "\"algo\":\"bf16\",\"ms\":%.4f,\"gflops\":%.2f,\"frac_bf16_peak\":%.4f,\"rel_err\":%.3e}",
                              c.name.c_str(), shape, c.count, c.gflop(), t, ms, gf, gf / (2 * peak[t]), e / m);
                json += js;
            } else {
                net_bf16[t] += pick_ms * c.count;
            }
        }
    }
    double total_gflop = 0;
    for (const auto& c : cases) total_gflop += c.gflop() * c.count;
    std::printf("network convs: %.1f GFLOP\n", total_gflop);
    json += "],\"peak_gflops\":{";
    for (size_t i = 0; i < threads.size(); ++i) {
        int t = threads[i];
        std::printf("sum of conv medians x count, %d thread(s): direct only %.1f ms, auto (winograd where chosen) "
                    "%.1f ms with U stored, %.1f ms with U per call (the default)\n",
                    t, net_ms[t][0], net_ms[t][1], net_ms[t][2]);
        if (with_bf16) std::printf("  with --precision bf16 (bf16 where packed so, the default elsewhere): %.1f ms\n", net_bf16[t]);
        json += (i ? ",\"" : "\"") + std::to_string(t) + "\":" + std::to_string(peak[t]);
    }
    json += "},\"mem_bw_gbs\":{";
    for (size_t i = 0; i < threads.size(); ++i) {
        int t = threads[i];
        char js[96];
        std::snprintf(js, sizeof js, "%s\"%d\":{\"read\":%.2f,\"write\":%.2f}", i ? "," : "", t, bw[t].read, bw[t].write);
        json += js;
    }
    json += "},\"net_conv_ms\":{";
    for (size_t i = 0; i < threads.size(); ++i) {
        int t = threads[i];
        json += (i ? ",\"" : "\"") + std::to_string(t) + "\":{\"direct\":" + std::to_string(net_ms[t][0]) +
                ",\"auto\":" + std::to_string(net_ms[t][1]) + ",\"auto_u_per_call\":" + std::to_string(net_ms[t][2]) + "}";
    }
    json += "}}";
    std::printf("%s\n", json.c_str());
    return 0;
}
