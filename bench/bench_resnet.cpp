// bench_resnet: whole torchvision ResNets (layers/resnet.h: BN folded, ReLU/residual fused) at
// batch 1.
//   default:  ResNet-18/50/101 x {224x224, 432x768, 864x1536} x {1, 2} threads, random weights
//             (He init, random BN statistics), median ms, GFLOP/s = the direct convs' FLOPs / time
//             (where Winograd runs, not --exact, an effective rate that may exceed the FMA peak),
//             exec GF/s = the FLOPs executed / time (Winograd's convs by their N^2 GEMMs:
//             ConvCase::exec_gflop), %peak = exec GF/s / the FMA peak.
//   --weights FILE --depth D --h H --w W --threads T [--reps R] [--input X.f32] [--output Y.f32]
//             one case on exported weights (bench/compare): prints one JSON line with the median
//             and the peak RSS; --input/--output are raw float32 [1,3,H,W] / C5 tensors.
//   default with --depth D and/or --h H --w W: only that depth / size (of the three).
//   --precision fp32|bf16|fp16   the GEMM layers' precision (docs/perf.md "bf16"; default fp32)
//   --exact   disables Winograd.
//   --profile (one case) also prints, before the JSON line, the per-stage mean ms (stem, layer1-4)
//   --wino-weights per-call|stored   how Winograd weights are kept (engine/pack_options.h; default per-call)
// Last line: JSON summary.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "bench/common.h"
#include "engine/ctx.h"
#include "engine/parallel.h"
#include "layers/resnet.h"
#include "weights_io/tensor_file.h"
#include "weights_io/weight_store.h"

using namespace p3d;
using namespace p3d::bench;

namespace {

// torchvision-named random weights for one ResNet depth.
void write_random_resnet(int depth, const std::string& path) {
    std::mt19937 rng(depth);
    std::normal_distribution<float> nd(0.f, 1.f);
    std::uniform_real_distribution<float> ud(0.5f, 1.5f);
    TensorWriter tw;
    auto conv = [&](const std::string& name, int cout, int cin, int k) {
        std::vector<float> w((size_t)cout * cin * k * k);
        const float sd = std::sqrt(2.f / (cin * k * k));
        for (auto& v : w) v = nd(rng) * sd;
        tw.add_f32(name + ".weight", {cout, cin, k, k}, w.data());
    };
    auto bn = [&](const std::string& name, int c) {
        std::vector<float> g(c), b(c), m(c), v(c);
        for (int i = 0; i < c; ++i) g[i] = ud(rng) * 0.5f, b[i] = 0.1f * nd(rng), m[i] = 0.1f * nd(rng), v[i] = ud(rng);
        tw.add_f32(name + ".weight", {c}, g.data());
        tw.add_f32(name + ".bias", {c}, b.data());
        tw.add_f32(name + ".running_mean", {c}, m.data());
        tw.add_f32(name + ".running_var", {c}, v.data());
        int64_t nbt = 0;
        tw.add_i64(name + ".num_batches_tracked", {}, &nbt);
    };
    const bool bottle = resnet_uses_bottleneck(depth);
    const auto blocks = resnet_blocks(depth);
    conv("conv1", 64, 3, 7);
    bn("bn1", 64);
    int in = 64;
    for (int s = 0; s < 4; ++s) {
        const int planes = 64 << s, outc = bottle ? planes * 4 : planes;
        for (int b = 0; b < blocks[s]; ++b) {
            const std::string p = "layer" + std::to_string(s + 1) + "." + std::to_string(b);
            const int st = (b == 0 && s > 0) ? 2 : 1;
            if (bottle) {
                conv(p + ".conv1", planes, in, 1), bn(p + ".bn1", planes);
                conv(p + ".conv2", planes, planes, 3), bn(p + ".bn2", planes);
                conv(p + ".conv3", outc, planes, 1), bn(p + ".bn3", outc);
            } else {
                conv(p + ".conv1", planes, in, 3), bn(p + ".bn1", planes);
                conv(p + ".conv2", planes, planes, 3), bn(p + ".bn2", planes);
            }
            if (b == 0 && (st != 1 || in != outc)) conv(p + ".downsample.0", outc, in, 1), bn(p + ".downsample.1", outc);
            in = outc;
        }
    }
    tw.save(path);
}

double model_gflop(int depth, int h, int w) {
    double g = 0;
    for (const auto& c : resnet_conv_cases(depth, h, w)) g += c.gflop() * c.count;
    return g;
}
double model_exec_gflop(int depth, int h, int w, bool exact) {
    double g = 0;
    for (const auto& c : resnet_conv_cases(depth, h, w)) g += c.exec_gflop(exact) * c.count;
    return g;
}

struct Runner {
    ResNet net;
    Ctx ctx;
    // The file is closed after loading (the layers hold packed copies), so its mapping does not
    // count in the peak RSS.
    Runner(const std::string& path, int depth, bool exact, WinoWeights store, Precision prec = Precision::fp32) {
        TensorFile file = TensorFile::open(path);
        WeightStore ws(file);
        ws.wino_weights = exact ? WinoWeights::none : store;
        ws.precision = prec;
        ResNetConfig cfg;
        cfg.depth = depth;
        net.load(ws, "", cfg);
        ws.check_all_used();
        ctx.exact = exact;
    }
    // One frame: x [1, 3, H, W] -> C5; the Tensor lives in ctx.arena.
    Tensor run(const Tensor& x) { return net.forward(x, ctx)[3]; }
};

std::vector<float> read_f32(const std::string& path, size_t n) {
    std::vector<float> v(n);
    std::ifstream f(path, std::ios::binary);
    if (!f.read(reinterpret_cast<char*>(v.data()), (std::streamsize)(n * 4))) {
        std::fprintf(stderr, "%s: cannot read %zu floats\n", path.c_str(), n);
        std::exit(2);
    }
    return v;
}

}  // namespace

int main(int argc, char** argv) {
    std::string weights, input, output;
    int depth = 0, H = 0, W = 0, threads = 0, reps = 0;
    bool exact = false;
    WinoWeights store = WinoWeights::per_call;
    Precision prec = Precision::fp32;
    bool profile = false;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        auto next = [&]() -> std::string {
            if (i + 1 >= argc) {
                std::fprintf(stderr, "%s needs a value\n", a.c_str());
                std::exit(2);
            }
            return argv[++i];
        };
        if (a == "--weights") weights = next();
        else if (a == "--input") input = next();
        else if (a == "--output") output = next();
        else if (a == "--depth") depth = std::atoi(next().c_str());
        else if (a == "--h") H = std::atoi(next().c_str());
        else if (a == "--w") W = std::atoi(next().c_str());
        else if (a == "--threads") threads = std::atoi(next().c_str());
        else if (a == "--reps") reps = std::atoi(next().c_str());
        else if (a == "--exact") exact = true;
        else if (a == "--precision") prec = parse_precision_or_exit(next(), "bench_resnet");
        else if (a == "--profile") profile = true;
        else if (a == "--wino-weights") {
            if (!parse_wino_weights(next(), store)) {
                std::fprintf(stderr, "--wino-weights: per-call or stored\n");
                return 2;
            }
        } else {
            std::fprintf(stderr, "unknown option %s\n", a.c_str());
            return 2;
        }
    }
    if (!weights.empty()) {  // one case, for bench/compare
        if (depth <= 0 || H <= 0 || W <= 0 || threads <= 0) {
            std::fprintf(stderr, "--weights needs --depth, --h, --w and --threads\n");
            return 2;
        }
        set_num_threads(threads);
        Runner r(weights, depth, exact, store, prec);
        Tensor x = r.ctx.arena.alloc({1, 3, H, W});
        if (!input.empty()) {
            auto v = read_f32(input, (size_t)x.numel());
            std::memcpy(x.data(), v.data(), v.size() * 4);
        } else {
            x.fill(0.5f);
        }
        Tensor y;
        double ms = median_ms([&] { y = r.run(x); }, 2, reps > 0 ? reps : 7);
        if (profile) {  // separate runs, so the timed ones above carry no profiler cost
            const int pr = reps > 0 ? reps : 7;
            r.ctx.prof.reset();
            r.ctx.prof.enabled = true;
            for (int i = 0; i < pr; ++i) y = r.run(x);
            r.ctx.prof.enabled = false;
            for (const auto& e : r.ctx.prof.entries()) std::printf("stage %-16s %9.2f ms\n", e.name, e.total_ms / pr);
        }
        if (!output.empty()) {
            std::ofstream f(output, std::ios::binary);
            f.write(reinterpret_cast<const char*>(y.data()), (std::streamsize)(y.numel() * 4));
        }
        std::printf("{\"engine_ms\":%.3f,\"engine_rss_mb\":%.1f,\"out_shape\":\"%s\",\"arena_peak_mb\":%.1f,\"arena_reserved_mb\":%.1f}\n", ms,
                    peak_rss_mb(), y.shape().to_string().c_str(), r.ctx.arena.peak_in_use() / 1048576.0,
                    r.ctx.arena.bytes_reserved() / 1048576.0);
        return 0;
    }

    std::printf("%s\n", machine_line().c_str());
    const double peak1 = measure_fma_peak_gflops(1), peak2 = measure_fma_peak_gflops(2);
    std::printf("fma peak: 1 thread %.1f GFLOP/s, 2 threads %.1f GFLOP/s\n", peak1, peak2);
    std::printf("GFLOP/s: direct-conv FLOPs / time%s; execGF/s: FLOPs executed / time; %%peak of execGF/s\n",
                exact ? "" : " (effective where Winograd runs, marked *)");
    std::printf("%-10s %-10s %3s %10s %8s %8s %6s %8s\n", "model", "input", "thr", "median_ms", "GFLOP/s", "execGF/s",
                "%peak", "GFLOP");
    std::string json = "{\"bench\":\"bench_resnet\"," + machine_json_fields() +
                       ",\"exact\":" + std::string(exact ? "true" : "false") + ",\"cases\":[";
    bool first = true;
    const int sizes[3][2] = {{224, 224}, {432, 768}, {864, 1536}};
    for (int d : {18, 50, 101}) {
        if (depth > 0 && d != depth) continue;  // --depth D: that depth only
        const std::string path = "/tmp/p3d_bench_resnet" + std::to_string(d) + ".safetensors";
        write_random_resnet(d, path);
        Runner r(path, d, exact, store, prec);
        std::mt19937 rng(7);
        std::uniform_real_distribution<float> ud(-1.f, 1.f);
        for (const auto& sz : sizes) {
            if (H > 0 && W > 0 && (sz[0] != H || sz[1] != W)) continue;  // --h H --w W: that size only
            Tensor x = r.ctx.arena.alloc({1, 3, sz[0], sz[1]});
            for (int64_t i = 0; i < x.numel(); ++i) x.data()[i] = ud(rng);
            const double gf = model_gflop(d, sz[0], sz[1]), xgf = model_exec_gflop(d, sz[0], sz[1], exact);
            for (int t : {1, 2}) {
                set_num_threads(t);
                const int n = reps > 0 ? reps : (sz[0] >= 864 ? 5 : 9);
                double ms = median_ms([&] { Tensor y = r.run(x); }, 1, n);
                const double g = gf / (ms / 1e3), xg = xgf / (ms / 1e3), pk = t == 1 ? peak1 : peak2;
                std::printf("resnet%-4d %4dx%-5d %3d %10.2f %7.1f%s %8.1f %5.1f%% %8.1f\n", d, sz[0], sz[1], t, ms, g,
                            xgf < gf ? "*" : " ", xg, 100 * xg / pk, gf);
                std::fflush(stdout);
                char js[256];
                std::snprintf(js, sizeof js,
                              "%s{\"name\":\"resnet%d@%dx%d\",\"threads\":%d,\"ms\":%.3f,\"gflops\":%.2f,"
                              "\"exec_gflops\":%.2f,\"frac_peak\":%.4f}",
                              first ? "" : ",", d, sz[0], sz[1], t, ms, g, xg, xg / pk);
                json += js;
                first = false;
            }
        }
        std::remove(path.c_str());
    }
    char tail[128];
    std::snprintf(tail, sizeof tail, "],\"peak_gflops\":{\"1\":%.1f,\"2\":%.1f},\"peak_rss_mb\":%.1f}", peak1, peak2, peak_rss_mb());
    std::printf("%s%s\n", json.c_str(), tail);
    return 0;
}
