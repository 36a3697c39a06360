// bench_pro3d: the Pro3D 3D branch (docs/pro3d.md) at full size (pro3d_r101: R101, 864x1536,
// 6-channel stem, d = 512, 256x256 BEV, single-conv BEV encoder, 3 tasks; random weights).
//   bench_pro3d [--dir D] [--threads 2] [--reps 3] [--warmup 1] [--ks 1,10,50,100] [--sample 10] [--no-ref]
//               [--frame-only] [--dump PREFIX] [--precision fp32|bf16|fp16|fp16fma]  (the reference stays fp32)
//               [--conv-shapes]  (profile every conv shape apart: its path, geometry and input size)
// D (default /tmp/p3d_bench_pro3d) is filled once by bench/bench_pro3d_ref.py prepare (weights in
// the export format, one frame + prior + 100 prompts, per-stage GFLOP from torch's counter).
// Prints the FMA peak, then
//  1. one joint frame (K = 10) per stage: median ms, GFLOP, GFLOP/s, fraction of peak (from
//     torch's FLOP count, convs as direct convs: effective rates where Winograd runs);
//  2. the fusion + 3D side (everything after the image encoder) for each K, joint and
//     per_prompt. per_prompt runs one pass per prompt, so for K > --sample it runs --sample
//     passes and scales their cost by K / sample (each pass costs the same: 3 tokens).
// beside the PyTorch reference's cost of the same side for each K and mode (bench_pro3d_ref.py
// run, a child process in the same invocation, before the engine's runs; not with --no-ref),
// and a JSON summary as the last line (with the engine's peak RSS).
// --frame-only: part 1 only (no reference run, no side-over-K table). --dump PREFIX: after the
// timed runs, one more joint frame (K = 10) with stage taps writes PREFIX_<name>.f32 (raw
// float32): neck, fused, logits, context, bev, task<t>.<branch> (bench/compare/bev.sh).
#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/common.h"
#include "engine/ctx.h"
#include "engine/parallel.h"
#include "pro3d/models/bev/voxel_pool.h"
#include "pro3d/models/pro3d/model.h"
#include "weights_io/tensor_file.h"

using namespace p3d;

namespace {

const char* kStages[] = {"bev.img_backbone", "bev.img_neck", "pro3d.fusion", "bev.height_net",
                         "bev.lift_pool",    "pro3d.bev_encoder", "bev.head", "pro3d.decode"};

bool exists(const std::string& p) {
    struct stat s {};
    return stat(p.c_str(), &s) == 0;
}

double median(std::vector<double> v) {
    if (v.empty()) return 0;
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
}

// GFLOP (2 per multiply-add) of the two-way block: image side once, plus one token set of T.
double fusion_gflop(const Pro3DConfig& c, int64_t T, bool image_side) {
    const double N = (double)c.bev.feat_h() * c.bev.feat_w(), d = c.d(), ri = d / c.fusion_downsample,
                 m = c.fusion_mlp, t = (double)T;
    double f = 0;
    if (image_side) f += 3 * 2 * N * d * ri;
    f += 4 * 2 * t * d * d + 2 * 2 * t * t * d;            // self-attention
    f += 2 * t * d * ri + 2 * 2 * t * N * ri + 2 * t * ri * d;  // token -> image
    f += 2 * 2 * t * d * m;                                  // MLP
    f += 2 * 2 * t * d * ri + 2 * 2 * N * t * ri + 2 * N * ri * d;  // image -> token
    return f / 1e9;
}

}  // namespace

int main(int argc, char** argv) {
    std::string dir = "/tmp/p3d_bench_pro3d", ks_arg = "1,10,50,100", dump;
    int threads = 2, reps = 3, warmup = 1, sample = 10;
    bool ref = true, frame_only = false, conv_shapes = false;
    Precision precision = Precision::fp32;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        auto next = [&]() -> std::string {
            if (i + 1 >= argc) {
                std::fprintf(stderr, "bench_pro3d: %s needs a value\n", a.c_str());
                std::exit(2);
            }
            return argv[++i];
        };
        if (a == "--dir") dir = next();
        else if (a == "--threads") threads = std::atoi(next().c_str());
        else if (a == "--reps") reps = std::atoi(next().c_str());
        else if (a == "--warmup") warmup = std::atoi(next().c_str());
        else if (a == "--ks") ks_arg = next();
        else if (a == "--sample") sample = std::atoi(next().c_str());
        else if (a == "--no-ref") ref = false;
        else if (a == "--frame-only") frame_only = true;
        else if (a == "--conv-shapes") conv_shapes = true;
        else if (a == "--dump") dump = next();
        else if (a == "--precision") precision = bench::parse_precision_or_exit(next(), "bench_pro3d");
        else {
            std::fprintf(stderr, "bench_pro3d: unknown option %s\n", a.c_str());
            return 2;
        }
    }
    std::vector<int> ks;
    {
        std::stringstream ss(ks_arg);
        std::string t;
        while (std::getline(ss, t, ',')) ks.push_back(std::atoi(t.c_str()));
    }
    if (threads < 1 || reps < 1 || warmup < 0 || sample < 1 || ks.empty()) {
        std::fprintf(stderr, "bench_pro3d: bad --threads/--reps/--warmup/--sample/--ks\n");
        return 2;
    }
    const std::string root = bench::source_root();
    set_num_threads(threads);
    std::printf("bench_pro3d: pro3d_r101, %d threads, %d warm-up + %d reps, %s\n", threads, warmup, reps,
                bench::machine_line().c_str());
    const double peak = bench::measure_fma_peak_gflops(threads);
    std::printf("FMA peak (%d threads): %.1f GFLOP/s\n", threads, peak);
    std::printf("GFLOP/s, of peak: torch's FLOP count (direct convs) / time; effective (direct-FLOP-equivalent) "
                "where Winograd runs\n");
    std::fflush(stdout);
    if (!exists(dir + "/weights.safetensors") || !exists(dir + "/inputs.safetensors") || !exists(dir + "/flops.json")) {
        std::printf("preparing %s ...\n", dir.c_str());
        std::fflush(stdout);
        const std::string cmd = bench::reference_python() + " " + root + "/bench/bench_pro3d_ref.py prepare --dir " + dir;
        if (std::system(cmd.c_str()) != 0) {
            std::fprintf(stderr, "bench_pro3d: %s failed\n", cmd.c_str());
            return 1;
        }
    }
    std::map<int, std::pair<double, double>> ref_ms;  // K -> (joint, per_prompt) of the reference
    if (frame_only) ref = false;
    if (ref) {
        const std::string cmd = bench::reference_python() + " " + root + "/bench/bench_pro3d_ref.py run --dir " + dir +
                                " --threads " + std::to_string(threads) + " --reps " + std::to_string(reps) +
                                " --warmup " + std::to_string(warmup) + " --ks " + ks_arg + " --sample " +
                                std::to_string(sample) + " > " + dir + "/ref.json";
        std::printf("running the reference: %s\n", cmd.c_str());
        std::fflush(stdout);
        if (std::system(cmd.c_str()) != 0) {
            std::fprintf(stderr, "bench_pro3d: the reference run failed\n");
            return 1;
        }
        nlohmann::json rj;
        std::ifstream(dir + "/ref.json") >> rj;
        for (const auto& e : rj["side_over_k"])
            ref_ms[e["K"].get<int>()] = {e["joint_ms"].get<double>(), e["per_prompt_ms"].get<double>()};
    }
    Pro3DModel model;
    {
        TensorFile f = TensorFile::open(dir + "/weights.safetensors");
        WeightStore ws(f);
        ws.precision = precision;
        model.load(ws);
    }
    const Pro3DConfig& cfg = model.config();
    const BevHeightConfig& b = cfg.bev;
    TensorFile inf = TensorFile::open(dir + "/inputs.safetensors");
    Tensor img = inf.read_f32(*inf.find("in/img")), prior = inf.read_f32(*inf.find("in/prior"));
    Tensor cam = inf.read_f32(*inf.find("in/cam_vec")), geom = inf.read_f32(*inf.find("in/geom_xyz"));
    Tensor pb = inf.read_f32(*inf.find("in/prompt_boxes")), pc = inf.read_f32(*inf.find("in/prompt_classes"));
    std::vector<int> classes;
    for (int64_t i = 0; i < pc.numel(); ++i) classes.push_back((int)pc.data()[i]);
    const int kmax = (int)classes.size();
    for (int k : ks)
        if (k < 1 || k > kmax) {
            std::fprintf(stderr, "bench_pro3d: K = %d outside [1, %d]\n", k, kmax);
            return 2;
        }
    const FrustumPlan plan = build_frustum_plan_from_points(geom.data(), b.num_bins(), b.feat_h(), b.feat_w(), b.grid());
    nlohmann::json flops;
    std::ifstream(dir + "/flops.json") >> flops;
    const double lift_gf = 2.0 * b.num_bins() * b.context_channels * b.feat_h() * b.feat_w() / 1e9;

    Ctx ctx;
    ctx.prof.enabled = true;
    ctx.prof.conv_shapes = conv_shapes;
    BoxDecoder dec(b.decode());
    // Runs fn warmup + reps times with the profiler; per-stage medians and the total.
    auto measure = [&](auto&& fn, std::map<std::string, double>& stage_ms) {
        std::map<std::string, std::vector<double>> st;
        std::vector<double> tot;
        for (int i = 0; i < warmup + reps; ++i) {
            ctx.prof.reset();
            ctx.prof.enabled = true;
            const auto t0 = std::chrono::steady_clock::now();
            fn();
            const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
            if (i < warmup) continue;
            tot.push_back(ms);
            for (const auto& e : ctx.prof.entries()) st[e.name].push_back(e.total_ms);
        }
        stage_ms.clear();
        for (auto& [n, v] : st) stage_ms[n] = median(v);
        return median(tot);
    };
    BevHeadOutputs out;
    std::vector<Pro3DPromptBox> kept;
    auto joint = [&](int k) {
        Tensor x = model.image_input(img, &prior, ctx);
        model.forward(x, cam, plan, pb.data(), classes.data(), k, ctx, out);
        std::vector<Box3D> boxes;
        auto t = ctx.prof.scope("pro3d.decode");
        dec.decode(out.tasks, 0, boxes);
    };
    auto per_prompt = [&](int k) {
        Tensor x = model.image_input(img, &prior, ctx);
        model.forward_per_prompt(x, cam, plan, pb.data(), classes.data(), k, ctx, dec, kept);
    };

    // 1. one joint frame, K = 10, per stage
    const int k_frame = std::min(10, kmax);
    std::map<std::string, double> sm;
    const double frame_ms = measure([&] { joint(k_frame); }, sm);
    std::map<std::string, double> gf = {{"bev.img_backbone", flops["bev.img_backbone"].get<double>()},
                                        {"bev.img_neck", flops["bev.img_neck"].get<double>()},
                                        {"pro3d.fusion", fusion_gflop(cfg, 3 * k_frame, true)},
                                        {"bev.height_net", flops["bev.height_net"].get<double>()},
                                        {"bev.lift_pool", lift_gf},
                                        {"pro3d.bev_encoder", flops["pro3d.bev_encoder"].get<double>()},
                                        {"bev.head", flops["bev.head"].get<double>()},
                                        {"pro3d.decode", 0.0}};
    std::printf("\njoint frame, K = %d (median of %d)\n%-20s %10s %10s %10s %8s\n", k_frame, reps, "stage", "ms",
                "GFLOP", "GFLOP/s", "of peak");
    nlohmann::json js_st;
    double tot_gf = 0;
    for (const char* s : kStages) {
        const double ms = sm.count(s) ? sm[s] : 0, g = gf[s], rate = ms > 0 ? g / (ms / 1e3) : 0;
        tot_gf += g;
        std::printf("%-20s %10.1f %10.2f %10.1f %7.1f%%\n", s, ms, g, rate, 100 * rate / peak);
        js_st[s] = {{"ms", ms}, {"gflop", g}, {"gflops", rate}, {"of_peak", rate / peak}};
    }
    std::printf("%-20s %10.1f %10.2f %10.1f %7.1f%%\n", "total", frame_ms, tot_gf, tot_gf / (frame_ms / 1e3),
                100 * tot_gf / (frame_ms / 1e3) / peak);
    for (const auto& [n, ms] : sm)  // the profiler's finer scopes (conv paths, ResNet stages), nested in the above
        if (std::find_if(std::begin(kStages), std::end(kStages), [&](const char* k) { return n == k; }) == std::end(kStages))
            std::printf("  %-28s %8.1f ms\n", n.c_str(), ms);
    std::fflush(stdout);

    const double eng_rss = bench::peak_rss_mb();
    if (!dump.empty()) {
        Pro3DTaps taps;
        BevHeadOutputs o;
        Tensor x = model.image_input(img, &prior, ctx);
        model.forward(x, cam, plan, pb.data(), classes.data(), k_frame, ctx, o, &taps);
        bench::write_f32(dump + "_neck.f32", taps.bev.img_neck);
        bench::write_f32(dump + "_fused.f32", taps.fused);
        bench::write_f32(dump + "_logits.f32", taps.bev.height_logits);
        bench::write_f32(dump + "_context.f32", taps.bev.context);
        bench::write_f32(dump + "_bev.f32", taps.bev.bev);
        const char* br[6] = {"reg", "height", "dim", "rot", "vel", "heatmap"};
        for (int t = 0; t < o.num_tasks; ++t) {
            const Tensor* mine[6] = {&o.tasks[t].reg, &o.tasks[t].height, &o.tasks[t].dim,
                                     &o.tasks[t].rot, &o.tasks[t].vel,    &o.tasks[t].heatmap};
            for (int b = 0; b < 6; ++b)
                bench::write_f32(dump + "_task" + std::to_string(t) + "." + br[b] + ".f32", *mine[b]);
        }
    }

    // 2. fusion + 3D side over K
    auto side_ms = [&](const std::map<std::string, double>& m) {
        double s = 0;
        for (const char* n : kStages) {  // the graph's stages (the profiler also holds per-conv sub-stages)
            const std::string name = n;
            auto it = m.find(name);
            if (name != "bev.img_backbone" && name != "bev.img_neck" && it != m.end()) s += it->second;
        }
        return s;
    };
    std::printf("\nfusion + 3D side (after the image encoder), ms\n%-6s %12s %12s %12s %12s %12s %8s %8s\n", "K",
                "joint", "per_prompt", "pp fusion", "torch joint", "torch pp", "j x", "pp x");
    nlohmann::json js_k = nlohmann::json::array();
    std::map<int, std::pair<double, double>> pp_cache;  // passes run -> (side ms, fusion ms)
    for (int k : frame_only ? std::vector<int>{} : ks) {
        measure([&] { joint(k); }, sm);
        const double j_ms = side_ms(sm);
        const int run = std::min(k, sample);
        if (!pp_cache.count(run)) {
            measure([&] { per_prompt(run); }, sm);
            pp_cache[run] = {side_ms(sm), sm["pro3d.fusion"]};
        }
        const double scale = (double)k / run;
        const double p_ms = pp_cache[run].first * scale, pf_ms = pp_cache[run].second * scale;
        const double rj_ms = ref ? ref_ms[k].first : 0.0, rp_ms = ref ? ref_ms[k].second : 0.0;
        std::printf("%-6d %12.1f %12.1f %12.1f %12.1f %12.1f %8.2f %8.2f%s\n", k, j_ms, p_ms, pf_ms, rj_ms, rp_ms,
                    j_ms > 0 ? rj_ms / j_ms : 0.0, p_ms > 0 ? rp_ms / p_ms : 0.0,
                    run < k ? ("  (per_prompt: " + std::to_string(run) + " passes x " + std::to_string(k) + "/" +
                               std::to_string(run) + ")").c_str()
                            : "");
        js_k.push_back({{"K", k}, {"joint_ms", j_ms}, {"per_prompt_ms", p_ms}, {"per_prompt_fusion_ms", pf_ms},
                        {"per_prompt_passes_run", run}, {"joint_fusion_gflop", fusion_gflop(cfg, 3 * k, true)},
                        {"torch_joint_ms", rj_ms}, {"torch_per_prompt_ms", rp_ms}});
        std::fflush(stdout);
    }
    std::printf("arena: peak in use %.0f MB\n", ctx.arena.peak_in_use() / 1048576.0);
    nlohmann::json js = {{"name", "pro3d_r101@" + std::to_string(b.final_h) + "x" + std::to_string(b.final_w)},
                         {"cpu", bench::cpu_model()},
                         {"isa", bench::kernel_isa()},
                         {"threads", threads},
                         {"fma_peak_gflops", peak},
                         {"frame_k", k_frame},
                         {"frame_ms", frame_ms},
                         {"engine_rss_mb", eng_rss},
                         {"stages", js_st},
                         {"side_over_k", js_k}};
    std::printf("%s\n", js.dump().c_str());
    return 0;
}
