// bench_bev: the BEVHeight network (full-size R101 config, 864x1536, random weights) in this
// engine and in the PyTorch reference of the same graph, side by side in one invocation.
//   bench_bev [--dir D] [--threads 2] [--rounds 2] [--reps 3] [--warmup 1] [--preset r101_256x256]
//             [--no-ref] [--jemalloc] [--wino-weights per-call|stored] [--dump PREFIX]
// D (default /tmp/p3d_bench_bev) is filled once by `bench/bench_bev_ref.py prepare` (weights file
// in the export format + one frame). Each round runs the reference (a child python process:
// bench/bench_bev_ref.py run) and then the engine, alternating, so both see similar machine load.
// Prints per stage the median ms of each, the ratio, peak RSS of each, output agreement, and a
// JSON summary as the last line.
// --dump PREFIX: after the timed rounds (and the peak-RSS reading), one more forward with stage
// taps writes PREFIX_<name>.f32 (raw float32): neck, logits, context, bev, task<t>.<branch>
// (bench/compare/bev.sh compares them with ONNX Runtime and PyTorch).
#include <sys/stat.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/common.h"
#include "engine/ctx.h"
#include "engine/parallel.h"
#include "pro3d/models/bev/model.h"
#include "weights_io/tensor_file.h"

using namespace p3d;

namespace {

const char* kStages[] = {"bev.img_backbone", "bev.img_neck", "bev.height_net", "bev.lift_pool",
                         "bev.trunk",        "bev.bev_neck", "bev.head"};

bool exists(const std::string& p) {
    struct stat s {};
    return stat(p.c_str(), &s) == 0;
}

std::string run_capture(const std::string& cmd) {
    std::string out;
    FILE* f = popen(cmd.c_str(), "r");
    if (!f) return out;
    char buf[4096];
    while (fgets(buf, sizeof buf, f)) out += buf;
    if (pclose(f) != 0) {
        std::fprintf(stderr, "bench_bev: command failed: %s\n%s\n", cmd.c_str(), out.c_str());
        std::exit(1);
    }
    return out;
}

nlohmann::json last_json_line(const std::string& s) {
    size_t e = s.find_last_not_of("\n ");
    size_t b = s.rfind('\n', e);
    return nlohmann::json::parse(s.substr(b == std::string::npos ? 0 : b + 1, e - (b == std::string::npos ? 0 : b + 1) + 1));
}

double median(std::vector<double> v) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
}

double vm_hwm_mb() {  // peak resident set of this process
    std::ifstream f("/proc/self/status");
    std::string line;
    while (std::getline(f, line))
        if (line.rfind("VmHWM:", 0) == 0) return std::atof(line.c_str() + 6) / 1024.0;
    return bench::peak_rss_mb();
}

}  // namespace

int main(int argc, char** argv) {
    std::string dir = "/tmp/p3d_bench_bev", preset = "r101_256x256", dump;
    int threads = 2, rounds = 2, reps = 3, warmup = 1;
    bool ref = true, jemalloc = false;
    WinoWeights store = WinoWeights::per_call;
    Precision prec = Precision::fp32;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        auto next = [&]() -> std::string {
            if (i + 1 >= argc) {
                std::fprintf(stderr, "bench_bev: %s needs a value\n", a.c_str());
                std::exit(2);
            }
            return argv[++i];
        };
        if (a == "--dir") dir = next();
        else if (a == "--threads") threads = std::atoi(next().c_str());
        else if (a == "--rounds") rounds = std::atoi(next().c_str());
        else if (a == "--reps") reps = std::atoi(next().c_str());
        else if (a == "--warmup") warmup = std::atoi(next().c_str());
        else if (a == "--preset") preset = next();
        else if (a == "--no-ref") ref = false;
        else if (a == "--jemalloc") jemalloc = true;
        else if (a == "--dump") dump = next();
        else if (a == "--precision") prec = bench::parse_precision_or_exit(next(), "bench_bev");
        else if (a == "--wino-weights") {
            if (!bench::parse_wino_weights(next(), store)) {
                std::fprintf(stderr, "bench_bev: --wino-weights: per-call or stored\n");
                return 2;
            }
        } else {
            std::fprintf(stderr, "bench_bev: unknown option %s\n", a.c_str());
            return 2;
        }
    }
    if (threads < 1 || rounds < 1 || reps < 1 || warmup < 0) {
        std::fprintf(stderr, "bench_bev: bad --threads/--rounds/--reps/--warmup\n");
        return 2;
    }
    const std::string root = bench::source_root();
    const std::string py = bench::reference_python() + " " + root + "/bench/bench_bev_ref.py";
    set_num_threads(threads);
    std::printf("bench_bev: %s, %d threads, %d rounds x (%d warm-up + %d reps), machine: %s\n", preset.c_str(), threads,
                rounds, warmup, reps, bench::machine_line().c_str());
    std::printf("FMA peak (%d threads): %.1f GFLOP/s\n", threads, bench::measure_fma_peak_gflops(threads));
    std::fflush(stdout);
    if (!exists(dir + "/weights.safetensors") || !exists(dir + "/inputs.safetensors")) {
        std::printf("preparing %s ...\n", dir.c_str());
        std::fflush(stdout);
        run_capture(py + " prepare --dir " + dir + " --preset " + preset);
    }

    // engine: load (the mapped file is released after load; packed weights stay)
    BevHeightModel model;
    double weights_mb = 0;
    {
        TensorFile f = TensorFile::open(dir + "/weights.safetensors");
        for (const TensorInfo& t : f.tensors()) weights_mb += (double)(t.end - t.begin) / (1024.0 * 1024.0);
        WeightStore ws(f);
        ws.wino_weights = store;
        ws.precision = prec;
        model.load(ws);
    }
    const double rss_after_load = vm_hwm_mb();
    TensorFile inf = TensorFile::open(dir + "/inputs.safetensors");
    Tensor img = inf.read_f32(*inf.find("in/img")), cam = inf.read_f32(*inf.find("in/cam_vec"));
    Tensor geom = inf.read_f32(*inf.find("in/geom_xyz"));
    const BevHeightConfig& cfg = model.config();
    const FrustumPlan plan =
        build_frustum_plan_from_points(geom.data(), cfg.num_bins(), cfg.feat_h(), cfg.feat_w(), cfg.grid());

    Ctx ctx;
    BevHeadOutputs out;
    std::map<std::string, std::vector<double>> eng, refs;
    std::vector<double> eng_total, ref_total;
    double ref_rss = 0;
    for (int r = 0; r < rounds; ++r) {
        if (ref) {
            std::string env = jemalloc ? "LD_PRELOAD=libjemalloc.so.2 MALLOC_CONF=dirty_decay_ms:-1,muzzy_decay_ms:-1 " : "";
            nlohmann::json j = last_json_line(run_capture(env + py + " run --dir " + dir + " --threads " +
                                                          std::to_string(threads) + " --warmup " +
                                                          std::to_string(warmup) + " --reps " + std::to_string(reps)));
            for (const char* s : kStages) refs[s].push_back(j["stages"].value(s, 0.0));
            ref_total.push_back(j["total_ms"].get<double>());
            ref_rss = std::max(ref_rss, j["peak_rss_mb"].get<double>());
            std::printf("round %d: reference %.0f ms\n", r, j["total_ms"].get<double>());
        }
        for (int i = 0; i < warmup + reps; ++i) {
            ctx.prof.reset();
            ctx.prof.enabled = true;
            auto t0 = std::chrono::steady_clock::now();
            model.forward(img, cam, plan, ctx, out);
            const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
            if (i < warmup) continue;
            eng_total.push_back(ms);
            for (const auto& e : ctx.prof.entries()) eng[e.name].push_back(e.total_ms);
        }
        std::printf("round %d: engine %.0f ms\n", r, median(std::vector<double>(eng_total.end() - reps, eng_total.end())));
        std::fflush(stdout);
    }
    const double eng_rss = vm_hwm_mb();
    if (!dump.empty()) {
        BevHeightTaps taps;
        BevHeadOutputs o;
        model.forward(img, cam, plan, ctx, o, &taps);
        bench::write_f32(dump + "_neck.f32", taps.img_neck);
        bench::write_f32(dump + "_logits.f32", taps.height_logits);
        bench::write_f32(dump + "_context.f32", taps.context);
        bench::write_f32(dump + "_bev.f32", taps.bev);
        const char* br[6] = {"reg", "height", "dim", "rot", "vel", "heatmap"};
        for (int t = 0; t < o.num_tasks; ++t) {
            const Tensor* mine[6] = {&o.tasks[t].reg, &o.tasks[t].height, &o.tasks[t].dim,
                                     &o.tasks[t].rot, &o.tasks[t].vel,    &o.tasks[t].heatmap};
            for (int b = 0; b < 6; ++b)
                bench::write_f32(dump + "_task" + std::to_string(t) + "." + br[b] + ".f32", *mine[b]);
        }
    }

    // agreement with the reference's last forward (same weights and frame)
    double max_rel = -1;
    if (ref && exists(dir + "/ref_out.safetensors")) {
        TensorFile rf = TensorFile::open(dir + "/ref_out.safetensors");
        max_rel = 0;
        const char* br[6] = {"reg", "height", "dim", "rot", "vel", "heatmap"};
        for (int t = 0; t < out.num_tasks; ++t) {
            const Tensor* mine[6] = {&out.tasks[t].reg, &out.tasks[t].height, &out.tasks[t].dim,
                                     &out.tasks[t].rot, &out.tasks[t].vel,    &out.tasks[t].heatmap};
            for (int b = 0; b < 6; ++b) {
                const TensorInfo* ti = rf.find("task" + std::to_string(t) + "." + br[b]);
                if (!ti) continue;
                Tensor e = rf.read_f32(*ti);
                double num = 0, den = 0;
                for (int64_t k = 0; k < e.numel(); ++k) {
                    num = std::max(num, (double)std::fabs(mine[b]->data()[k] - e.data()[k]));
                    den = std::max(den, (double)std::fabs(e.data()[k]));
                }
                max_rel = std::max(max_rel, num / std::max(den, 1e-12));
            }
        }
    }

    std::printf("\n%-18s %12s %12s %8s\n", "stage (median)", "engine ms", "torch ms", "speedup");
    nlohmann::json js_st;
    for (const char* s : kStages) {
        const double e = median(eng[s]), t = ref ? median(refs[s]) : 0;
        std::printf("%-18s %12.1f %12.1f %8.2f\n", s, e, t, e > 0 && t > 0 ? t / e : 0.0);
        js_st[s] = {{"engine_ms", e}, {"torch_ms", t}};
    }
    for (const auto& [name, v] : eng) {  // engine-only sub-stages (e.g. bev.head.mid)
        bool top = false;
        for (const char* s : kStages) top = top || name == s;
        if (!top) std::printf("  %-16s %12.1f %12s %8s\n", name.c_str(), median(v), "-", "");
    }
    const double et = median(eng_total), tt = ref ? median(ref_total) : 0;
    std::printf("%-18s %12.1f %12.1f %8.2f\n", "total", et, tt, tt > 0 ? tt / et : 0.0);
    std::printf("peak RSS: engine %.0f MB (after load %.0f MB; weights %.0f MB), torch %.0f MB%s\n", eng_rss,
                rss_after_load, weights_mb, ref_rss, jemalloc ? " (jemalloc)" : "");
    std::printf("engine arena: peak in use %.0f MB, reserved %.0f MB in %zu blocks\n", ctx.arena.peak_in_use() / 1048576.0,
                ctx.arena.bytes_reserved() / 1048576.0, ctx.arena.blocks_created());
    if (max_rel >= 0) std::printf("head outputs vs reference: max |diff| / max |ref| = %.2e\n", max_rel);
    nlohmann::json js = {{"name", "bevheight_" + preset + "@" + std::to_string(cfg.final_h) + "x" +
                                      std::to_string(cfg.final_w)},
                         {"threads", threads},
                         {"engine_ms", et},
                         {"torch_ms", tt},
                         {"speedup", tt > 0 ? tt / et : 0.0},
                         {"engine_rss_mb", eng_rss},
                         {"engine_rss_after_load_mb", rss_after_load},
                         {"weights_mb", weights_mb},
                         {"torch_rss_mb", ref_rss},
                         {"head_max_rel_diff", max_rel},
                         {"stages", js_st}};
    std::printf("%s\n", js.dump().c_str());
    return 0;
}
