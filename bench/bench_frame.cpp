// bench_frame: one whole Pro3D frame through the public API (pro3d/api/pro3d.h), the path a user's
// program takes: pixels + calibration + scene prior in, linked 2D/3D detections out, with Pro3D's
// own 2D detector (DINO R50 4-scale at 864x1536) prompting the Pro3D R101 3D branch (864x1536,
// 256x256 BEV); random weights. The PyTorch reference runs the same frame in the same invocation.
//   bench_frame [--dir D] [--threads 2] [--reps 3] [--warmup 1] [--no-ref] [--winograd per-call|stored|off]
//               [--precision fp32|bf16|fp16|fp16fma]   (Options::precision; the reference stays fp32)
// D (default /tmp/p3d_bench_frame) is filled once by bench/bench_frame_ref.py prepare (both weights
// files, frame + prior PNG, DAIR calibration, the 2D score cut that keeps 10 prompts, GFLOP).
// Prints the FMA peak, per stage (Result::timing: preprocess, detect2d, network, decode) the
// engine's and the reference's median ms, the ratio, GFLOP/s and fraction of the peak (from the
// reference's FLOP count, convs as direct convs: effective rates where Winograd runs), the engine's
// frame min / median / max over the reps (the minimum: the quiet-host figure on a shared machine), the
// frame's peak RSS against the weights' size, and a JSON summary as the last line.
#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "bench/common.h"
#include "pro3d/api/pro3d.h"

namespace {

bool exists(const std::string& p) {
    struct stat s {};
    return stat(p.c_str(), &s) == 0;
}

double file_mb(const std::string& p) {
    struct stat s {};
    return stat(p.c_str(), &s) == 0 ? s.st_size / 1048576.0 : 0.0;
}

double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v[v.size() / 2];
}

pro3d::Image view(const cv::Mat& m) {
    return {m.data, m.cols, m.rows, m.step[0], pro3d::PixelFormat::bgr};
}

int usage(const char* why) {
    std::fprintf(stderr, "bench_frame: %s\nusage: bench_frame [--dir D] [--threads N] [--reps R] [--warmup W] "
                 "[--no-ref] [--winograd per-call|stored|off] [--precision fp32|bf16|fp16|fp16fma]\n", why);
    return 2;
}

}  // namespace

int main(int argc, char** argv) {
    std::string dir = "/tmp/p3d_bench_frame", wino = "per-call", prec = "fp32";
    int threads = 2, reps = 3, warmup = 1;
    bool ref = true;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        auto next = [&]() -> const char* { return i + 1 < argc ? argv[++i] : nullptr; };
        const char* v = nullptr;
        if (a == "--no-ref") ref = false;
        else if ((a == "--dir" || a == "--threads" || a == "--reps" || a == "--warmup" || a == "--winograd" ||
                  a == "--precision") &&
                 (v = next())) {
            if (a == "--dir") dir = v;
            else if (a == "--precision") prec = v;
            else if (a == "--winograd") wino = v;
            else (a == "--threads" ? threads : a == "--reps" ? reps : warmup) = std::atoi(v);
        } else return usage(("bad argument " + a).c_str());
    }
    if (threads < 1 || reps < 1 || warmup < 0) return usage("bad --threads/--reps/--warmup");
    pro3d::Options opt;
    opt.threads = threads;
    if (wino == "per-call") opt.winograd = pro3d::Winograd::per_call;
    else if (wino == "stored") opt.winograd = pro3d::Winograd::stored;
    else if (wino == "off") opt.winograd = pro3d::Winograd::off;
    else return usage("bad --winograd");
    if (prec == "fp32") opt.precision = pro3d::Precision::fp32;
    else if (prec == "bf16") opt.precision = pro3d::Precision::bf16;
    else if (prec == "fp16") opt.precision = pro3d::Precision::fp16;
    else if (prec == "fp16fma") opt.precision = pro3d::Precision::fp16fma;
    else return usage("bad --precision (fp32, bf16, fp16 or fp16fma)");

    std::printf("bench_frame: Pro3D frame (DINO R50 + Pro3D R101, 864x1536), %s, %d threads, %d warm-up + %d reps, %s\n",
                prec.c_str(), threads, warmup, reps, p3d::bench::machine_line().c_str());
    const double peak = p3d::bench::measure_fma_peak_gflops(threads);
    std::printf("FMA peak (%d threads): %.1f GFLOP/s\n", threads, peak);
    std::printf("GFLOP/s, of peak: the reference's FLOPs (direct convs) / time%s\n",
                wino == "off" ? "" : "; effective (direct-FLOP-equivalent) where Winograd runs");
    std::fflush(stdout);
    const std::string py = p3d::bench::reference_python() + " " + p3d::bench::source_root() + "/bench/bench_frame_ref.py";
    if (!exists(dir + "/frame.json")) {
        std::printf("preparing %s ...\n", dir.c_str());
        std::fflush(stdout);
        if (std::system((py + " prepare --dir " + dir).c_str()) != 0) {
            std::fprintf(stderr, "bench_frame: bench_frame_ref.py prepare failed\n");
            return 1;
        }
    }
    nlohmann::json info;
    std::ifstream(dir + "/frame.json") >> info;

    // the reference first (a child process), so that the engine's peak RSS below is its own
    nlohmann::json rj;
    if (ref) {
        const std::string cmd = py + " run --dir " + dir + " --threads " + std::to_string(threads) + " --reps " +
                                std::to_string(reps) + " --warmup " + std::to_string(warmup) + " > " + dir + "/ref.json";
        std::printf("running the reference: %s\n", cmd.c_str());
        std::fflush(stdout);
        if (std::system(cmd.c_str()) != 0) {
            std::fprintf(stderr, "bench_frame: the reference run failed\n");
            return 1;
        }
        std::ifstream(dir + "/ref.json") >> rj;
    }

    opt.detector2d = dir + "/dino.safetensors";
    const auto t_open = std::chrono::steady_clock::now();
    std::optional<pro3d::Detector> det_open;
    try {
        det_open.emplace(pro3d::Detector::open(dir + "/pro3d.safetensors", opt));
    } catch (const pro3d::Error& e) {
        std::fprintf(stderr, "bench_frame: %s\n", e.what());
        return e.kind() == pro3d::Error::Kind::unsupported ? 4 : 2;
    }
    pro3d::Detector& det = *det_open;
    const double open_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_open).count();
    det.set_score_threshold_2d(info["score_threshold_2d"].get<float>());
    const pro3d::Calibration cal =
        pro3d::Calibration::load(dir + "/intr.json," + dir + "/l2c.json", pro3d::CalibFormat::dair);
    const cv::Mat img = cv::imread(dir + "/frame.png", cv::IMREAD_COLOR);
    const cv::Mat pri = cv::imread(dir + "/prior.png", cv::IMREAD_COLOR);
    if (img.empty() || pri.empty()) return usage(("cannot read " + dir + "/frame.png or prior.png").c_str());
    const pro3d::Image prior = view(pri);
    pro3d::Frame f;
    f.image = view(img);
    f.calib = &cal;
    f.prior = &prior;
    pro3d::Result r;
    std::map<std::string, std::vector<double>> st;
    std::vector<double> tot;
    for (int i = 0; i < warmup + reps; ++i) {
        const auto t0 = std::chrono::steady_clock::now();
        det.run(f, r);
        const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        if (i < warmup) continue;
        tot.push_back(ms);
        st["preprocess"].push_back(r.timing.preprocess_ms);
        st["detect2d"].push_back(r.timing.detect2d_ms);
        st["network"].push_back(r.timing.network_ms);
        st["decode"].push_back(r.timing.decode_ms);
    }
    const double g2d = info["gflop"]["detect2d"].get<double>(), g3d = info["gflop"]["network"].get<double>();
    const std::map<std::string, double> gf = {{"preprocess", 0.0}, {"detect2d", g2d}, {"network", g3d}, {"decode", 0.0}};
    std::printf("\nframe: %zu prompts, %zu 3D boxes (reference: %d prompts, %d boxes); open %.0f ms\n",
                r.detections2d.size(), r.boxes.size(), ref ? rj["num_prompts"].get<int>() : -1,
                ref ? rj["num_boxes"].get<int>() : -1, open_ms);
    std::printf("%-12s %9s %10s %10s %8s %10s %8s\n", "stage", "GFLOP", "engine ms", "GFLOP/s", "of peak", "torch ms",
                "speedup");
    nlohmann::json js_st;
    for (const char* s : {"preprocess", "detect2d", "network", "decode"}) {
        const double e = median(st[s]), g = gf.at(s), rate = e > 0 ? g / (e / 1e3) : 0.0;
        const double t = ref ? rj["stages"].value(s, 0.0) : 0.0;
        std::printf("%-12s %9.1f %10.1f %10.1f %7.1f%% %10.1f %8.2f\n", s, g, e, rate, 100 * rate / peak, t,
                    e > 0 ? t / e : 0.0);
        js_st[s] = {{"ms", e}, {"gflop", g}, {"gflops", rate}, {"of_peak", rate / peak}, {"torch_ms", t}};
    }
    const double te = median(tot), tr = ref ? rj["total_ms"].get<double>() : 0.0, tg = g2d + g3d;
    std::printf("%-12s %9.1f %10.1f %10.1f %7.1f%% %10.1f %8.2f\n", "total", tg, te, tg / (te / 1e3),
                100 * tg / (te / 1e3) / peak, tr, tr / te);
    // the spread of the frame over the reps: on a shared host the minimum is the quiet-host figure
    const double tmin = *std::min_element(tot.begin(), tot.end()), tmax = *std::max_element(tot.begin(), tot.end());
    std::printf("frame over %zu reps: min %.1f  median %.1f  max %.1f ms\n", tot.size(), tmin, te, tmax);
    const double wmb = file_mb(dir + "/pro3d.safetensors") + file_mb(dir + "/dino.safetensors");
    const double rss = p3d::bench::peak_rss_mb();
    std::printf("peak RSS %.0f MB = weights files %.0f MB + %.0f MB\n", rss, wmb, rss - wmb);
    nlohmann::json js = {{"name", "pro3d_frame_r50_r101@864x1536"},
                         {"cpu", p3d::bench::cpu_model()},
                         {"isa", p3d::bench::kernel_isa()},
                         {"threads", threads},
                         {"precision", prec},
                         {"fma_peak_gflops", peak},
                         {"frame_ms", te},
                         {"frame_min_ms", tmin},
                         {"frame_max_ms", tmax},
                         {"torch_frame_ms", tr},
                         {"speedup", tr > 0 ? tr / te : 0.0},
                         {"prompts", r.detections2d.size()},
                         {"peak_rss_mb", rss},
                         {"weights_mb", wmb},
                         {"stages", js_st}};
    std::printf("%s\n", js.dump().c_str());
    return 0;
}
