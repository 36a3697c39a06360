// bench_dino: DINO 4-scale (random weights) at 864x1536 by default, two cases: "r50" (ResNet-50)
// and "vit_s16" (ViT-S/16 + SimpleFeaturePyramid, config {"backbone": "vit"}), per stage (backbone,
// neck, encoder, query selection, decoder, post-process): median ms, GFLOP, GFLOP/s, for the
// engine and - in the same run - the PyTorch reference (bench/bench_dino_ref.py, which also
// writes the weights and the input), and the reference/engine time ratio.
// Usage: bench_dino [--case all|r50|vit_s16] [--h 864] [--w 1536] [--threads 2] [--reps 2]
//                   [--config JSON] [--no-ref] [--no-ref-flops] [--ref-warmup 1] [--tmp DIR] [--conv-shapes]
// (--conv-shapes: every conv shape profiled apart, with its path, geometry and input size)
// (--config is merged over each case's config; --no-ref-flops with --no-ref: no reference forward
// at all, GFLOP reported as 0)
// (the reference counts FLOPs with hooks during its first run; --ref-warmup 0 saves a forward on
// a slow machine, the engine always runs one warm-up frame)
// The machine is shared: note the load average printed with the figures.
//
// One case on given files (bench/compare/dino.sh; no reference run), one JSON line:
//   bench_dino --weights W.safetensors --input X.f32 --h H --w W [--threads 2] [--reps 2]
//              [--warmup 1] [--output PREFIX] [--topk-in IDX.i32] [--encoder-gemms]
// X.f32: the raw float32 input [1, 3, H, W]. Timed frames = forward + post-process, profiler on
// (per-stage ms). --output writes PREFIX_{logits,boxes,scores}.f32 (last decoder layer [Q, C],
// [Q, 4]; the two-stage scores [N]) and PREFIX_topk.i32 (the selection used, [Q]) of the last
// frame, and PREFIX_own_topk.i32 (the engine's own selection). --topk-in: every frame's two-stage
// top-k is replaced by the given selection (DinoModel::TopkHook, as the golden runner's near-tie
// alignment does; the caller checks the near-tie rule on PREFIX_scores). --encoder-gemms: after
// the timed frames, encoder layer 0's GEMMs (value / offset / attention-weight / output
// projections, the fused FFN) alone on [1, N, d], median of 5, in the JSON's "encoder_gemms".
#include <algorithm>
#include <cstdio>
#include <cstdint>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/common.h"
#include "engine/parallel.h"
#include "layers/linear.h"
#include "pro3d/models/dino/dino_model.h"


using namespace p3d;

static Precision g_precision = Precision::fp32;  // --precision: every model this bench loads
static bool g_conv_shapes = false;               // --conv-shapes: per-shape conv stages (Profiler::conv_shapes)

static std::string load_avg() {
    std::ifstream f("/proc/loadavg");
    std::string a, b, c;
    f >> a >> b >> c;
    return a + " " + b + " " + c;
}

struct BenchOpts {
    int H = 864, W = 1536, threads = 2, reps = 2, ref_warmup = 1;
    bool ref = true, ref_flops = true;
    std::string tmp = "/tmp";
};

// One case: the reference script writes weights + input (and times itself), then the engine runs.
static nlohmann::json run_case(const std::string& name, const std::string& cfg, const BenchOpts& o) {
    const int H = o.H, W = o.W, threads = o.threads, reps = o.reps, ref_warmup = o.ref_warmup;
    const bool ref = o.ref, ref_flops = o.ref_flops;
    const std::string& tmp = o.tmp;
    const std::string wpath = tmp + "/bench_dino_" + name + "_w.safetensors";
    const std::string xpath = tmp + "/bench_dino_" + name + "_x.safetensors";
    const std::string jpath = tmp + "/bench_dino_" + name + "_ref.json";
    const std::string script = bench::source_root() + "/bench/bench_dino_ref.py";
    std::ostringstream cmd;
    cmd << bench::reference_python() << " " << script << " --weights " << wpath << " --input " << xpath << " --h " << H << " --w "
        << W << " --threads " << threads << " --reps " << reps << " --warmup " << ref_warmup << " --config '" << cfg << "'"
        << (ref ? "" : " --no-time") << (ref || ref_flops ? "" : " --no-flops") << " > " << jpath;
    std::printf("load average before: %s\nrunning the reference: %s\n", load_avg().c_str(), cmd.str().c_str());
    std::fflush(stdout);
    if (std::system(cmd.str().c_str()) != 0) {
        std::fprintf(stderr, "bench_dino: the reference script failed\n");
        std::exit(1);
    }
    nlohmann::json rj;
    {
        std::ifstream f(jpath);
        rj = nlohmann::json::parse(f);
    }
    set_num_threads(threads);
    TensorFile f = TensorFile::open(wpath);
    WeightStore ws(f);
    ws.precision = g_precision;
    dino::DinoModel m;
    m.load(ws, dino::DinoConfig::from_json(ws.config(), wpath));
    ws.check_all_used();
    TensorFile xf = TensorFile::open(xpath);
    Tensor x = xf.read_f32(*xf.find("image"));
    Ctx ctx;
    auto run = [&] {
        dino::DinoOutput o = m.forward(x, ctx);
        m.post_process(o, (float)H, (float)W, ctx);
    };
    run();  // warm-up (first frame: arena blocks created)
    std::map<std::string, std::vector<double>> per;
    std::vector<double> totals;
    ctx.prof.enabled = true;
    ctx.prof.conv_shapes = g_conv_shapes;
    for (int r = 0; r < reps; ++r) {
        ctx.prof.reset();
        double t = bench::median_ms(run, 0, 1);
        totals.push_back(t);
        for (const auto& e : ctx.prof.entries()) per[e.name].push_back(e.total_ms);
    }
    auto median = [](std::vector<double> v) {
        std::sort(v.begin(), v.end());
        return v.empty() ? 0.0 : v[v.size() / 2];
    };
    const char* stages[] = {"backbone", "neck", "encoder", "query_select", "decoder", "post_process"};
    std::printf("\nDINO %s %dx%d, %d threads, %d reps (median); load average after: %s\n", name.c_str(), H, W, threads, reps,
                load_avg().c_str());
    std::printf("%-14s %9s %9s %10s %10s %10s %7s\n", "stage", "GFLOP", "eng ms", "eng GF/s", "ref ms", "ref GF/s",
                "ref/eng");
    double tot_gf = 0, tot_e = 0, tot_r = 0;
    nlohmann::json out;
    for (const char* s : stages) {
        const double gf = rj["stages"][s].value("gflop", 0.0);
        const double e = median(per[std::string("dino.") + s]);
        const double r = ref ? rj["stages"][s]["ms"].get<double>() : 0.0;
        tot_gf += gf;
        tot_e += e;
        tot_r += r;
        std::printf("%-14s %9.2f %9.1f %10.1f %10.1f %10.1f %7.2f\n", s, gf, e, e > 0 ? gf / e * 1e3 : 0.0, r,
                    r > 0 ? gf / r * 1e3 : 0.0, e > 0 ? r / e : 0.0);
        out[s] = {{"gflop", gf}, {"engine_ms", e}, {"ref_ms", r}};
    }
    // the profiler's finer scopes (encoder parts, conv paths, ResNet stages), nested in the above
    for (const auto& [name, v] : per) {
        const bool stage = name.rfind("dino.", 0) == 0 && std::count(name.begin(), name.end(), '.') == 1;
        if (!stage) std::printf("  %-26s %9.1f ms\n", name.c_str(), median(v));
    }
    const double te = median(totals), tr = ref ? rj["total_ms"].get<double>() : 0.0;
    std::printf("%-14s %9.2f %9.1f %10.1f %10.1f %10.1f %7.2f\n", "total", tot_gf, te, tot_gf / te * 1e3, tr,
                tr > 0 ? tot_gf / tr * 1e3 : 0.0, tr / te);
    std::printf("arena peak %.1f MB, peak RSS %.1f MB\n", ctx.arena.peak_in_use() / 1048576.0, bench::peak_rss_mb());
    out["total"] = {{"gflop", tot_gf}, {"engine_ms", te}, {"ref_ms", tr}, {"ratio", tr / te}};
    return out;
}

struct FileOpts {
    std::string weights, input, output, topk_in;
    int H = 0, W = 0, threads = 2, reps = 2, warmup = 1;
    bool encoder_gemms = false;
};

template <class T>
static std::vector<T> read_raw(const std::string& path, size_t n) {
    std::vector<T> v(n);
    std::ifstream f(path, std::ios::binary);
    if (!f.read(reinterpret_cast<char*>(v.data()), (std::streamsize)(n * sizeof(T))) || f.peek() != EOF) {
        std::fprintf(stderr, "bench_dino: %s does not hold exactly %zu values of %zu bytes\n", path.c_str(), n, sizeof(T));
        std::exit(2);
    }
    return v;
}

static void write_raw(const std::string& path, const void* p, size_t bytes) {
    std::ofstream f(path, std::ios::binary);
    if (!f.write(reinterpret_cast<const char*>(p), (std::streamsize)bytes)) {
        std::fprintf(stderr, "bench_dino: cannot write %s\n", path.c_str());
        std::exit(2);
    }
}

// Encoder layer 0's GEMMs alone on [1, N, d] (random values), median of 5 after one warm-up each.
static nlohmann::json encoder_gemms(const dino::DinoModel& m, int64_t N, Ctx& ctx) {
    const dino::EncoderLayer& e = m.enc.at(0);
    const int64_t d = m.cfg.d_model;
    Tensor x = ctx.arena.alloc({1, N, d});
    for (int64_t i = 0; i < x.numel(); ++i) x.data()[i] = (float)((i * 2654435761u) % 2001) / 1000.f - 1.f;
    nlohmann::json j;
    auto one = [&](const char* name, double flop_per_row, const std::function<Tensor()>& f) {
        Tensor keep;
        const double ms = bench::median_ms([&] { keep = f(); }, 1, 5);
        const double gf = flop_per_row * (double)N / 1e9;
        j[name] = {{"gflop", gf}, {"ms", ms}, {"gflops", gf / ms * 1e3}};
    };
    const MSDeformAttn& a = e.self_attn;
    one("value_proj", 2.0 * a.value_proj.in * a.value_proj.out, [&] { return a.value_proj.forward(x, ctx); });
    one("sampling_offsets", 2.0 * a.sampling_offsets.in * a.sampling_offsets.out,
        [&] { return a.sampling_offsets.forward(x, ctx); });
    one("attention_weights", 2.0 * a.attention_weights.in * a.attention_weights.out,
        [&] { return a.attention_weights.forward(x, ctx); });
    one("output_proj", 2.0 * a.output_proj.in * a.output_proj.out, [&] { return a.output_proj.forward(x, ctx); });
    one("ffn", 2.0 * (e.linear1.in * e.linear1.out + e.linear2.in * e.linear2.out),
        [&] { return feed_forward(e.linear1, e.linear2, x, ctx); });
    j["layers"] = m.enc.size();
    j["rows"] = N;
    return j;
}

// One case on given files (the header's second usage).
static int run_files(const FileOpts& o) {
    if (o.H <= 0 || o.W <= 0 || o.input.empty() || o.threads <= 0 || o.reps < 1 || o.warmup < 0) {
        std::fprintf(stderr, "bench_dino: --weights needs --input, --h, --w (and --threads >= 1, --reps >= 1)\n");
        return 2;
    }
    set_num_threads(o.threads);
    TensorFile f = TensorFile::open(o.weights);
    WeightStore ws(f);
    ws.precision = g_precision;
    dino::DinoModel m;
    m.load(ws, dino::DinoConfig::from_json(ws.config(), o.weights));
    ws.check_all_used();
    Tensor x = Tensor::empty({1, 3, o.H, o.W});
    {
        std::vector<float> v = read_raw<float>(o.input, (size_t)x.numel());
        std::copy(v.begin(), v.end(), x.data());
    }
    const int64_t Q = m.cfg.num_queries;
    std::vector<int32_t> forced, own;
    std::vector<float> scores;
    if (!o.topk_in.empty()) forced = read_raw<int32_t>(o.topk_in, (size_t)Q);
    // records the engine's scores and own selection, then applies --topk-in (if any)
    dino::DinoModel::TopkHook hook = [&](int64_t N, const float* s, int64_t q, int32_t* idx) {
        scores.assign(s, s + N);
        own.assign(idx, idx + q);
        if (!forced.empty()) std::copy(forced.begin(), forced.end(), idx);
    };
    const dino::DinoModel::TopkHook* hp = o.output.empty() && forced.empty() ? nullptr : &hook;
    Ctx ctx;
    dino::DinoOutput out;
    auto run = [&] {
        out = m.forward(x, ctx, nullptr, hp);
        m.post_process(out, (float)o.H, (float)o.W, ctx);
    };
    for (int i = 0; i < o.warmup; ++i) run();
    std::map<std::string, std::vector<double>> per;
    std::vector<double> totals;
    ctx.prof.enabled = true;
    ctx.prof.conv_shapes = g_conv_shapes;
    for (int r = 0; r < o.reps; ++r) {
        ctx.prof.reset();
        totals.push_back(bench::median_ms(run, 0, 1));
        for (const auto& e : ctx.prof.entries()) per[e.name].push_back(e.total_ms);
    }
    ctx.prof.enabled = false;
    const double rss = bench::peak_rss_mb(), arena_mb = ctx.arena.peak_in_use() / 1048576.0;
    auto median = [](std::vector<double> v) {
        std::sort(v.begin(), v.end());
        return v.empty() ? 0.0 : v[v.size() / 2];
    };
    nlohmann::json j;
    j["engine_ms"] = median(totals);
    j["times_ms"] = totals;
    j["engine_rss_mb"] = rss;
    j["arena_peak_mb"] = arena_mb;
    for (const auto& [name, v] : per) j["scopes"][name] = median(v);
    if (!o.output.empty()) {
        write_raw(o.output + "_logits.f32", out.logits.data(), (size_t)out.logits.numel() * 4);
        write_raw(o.output + "_boxes.f32", out.boxes.data(), (size_t)out.boxes.numel() * 4);
        write_raw(o.output + "_scores.f32", scores.data(), scores.size() * 4);
        write_raw(o.output + "_own_topk.i32", own.data(), own.size() * 4);
        const std::vector<int32_t>& used = forced.empty() ? own : forced;
        write_raw(o.output + "_topk.i32", used.data(), used.size() * 4);
        j["tokens"] = scores.size();
    }
    if (o.encoder_gemms) {
        int64_t N = 0;  // tokens of the levels (as the model computes them: conv output sizes)
        if (!scores.empty()) N = (int64_t)scores.size();
        else {
            dino::DinoModel::TopkHook count = [&](int64_t n, const float*, int64_t, int32_t*) { N = n; };
            m.forward(x, ctx, nullptr, &count);
        }
        j["encoder_gemms"] = encoder_gemms(m, N, ctx);
    }
    j["threads"] = o.threads;
    j["load_avg"] = load_avg();
    std::printf("%s\n", j.dump().c_str());
    return 0;
}

int main(int argc, char** argv) {
    int H = 864, W = 1536, threads = 2, reps = 2, ref_warmup = 1;
    bool ref = true, ref_flops = true;
    std::string cfg = "{}", tmp = "/tmp", which = "all";
    FileOpts fo;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        auto next = [&]() -> std::string {
            if (i + 1 >= argc) {
                std::fprintf(stderr, "bench_dino: %s needs a value\n", a.c_str());
                std::exit(2);
            }
            return argv[++i];
        };
        if (a == "--h") H = std::atoi(next().c_str());
        else if (a == "--w") W = std::atoi(next().c_str());
        else if (a == "--threads") threads = std::atoi(next().c_str());
        else if (a == "--reps") reps = std::atoi(next().c_str());
        else if (a == "--ref-warmup") ref_warmup = std::atoi(next().c_str());
        else if (a == "--config") cfg = next();
        else if (a == "--tmp") tmp = next();
        else if (a == "--no-ref") ref = false;
        else if (a == "--no-ref-flops") ref_flops = false;
        else if (a == "--case") which = next();
        else if (a == "--weights") fo.weights = next();
        else if (a == "--input") fo.input = next();
        else if (a == "--output") fo.output = next();
        else if (a == "--topk-in") fo.topk_in = next();
        else if (a == "--warmup") fo.warmup = std::atoi(next().c_str());
        else if (a == "--encoder-gemms") fo.encoder_gemms = true;
        else if (a == "--precision") g_precision = bench::parse_precision_or_exit(next(), "bench_dino");
        else if (a == "--conv-shapes") g_conv_shapes = true;
        else {
            std::fprintf(stderr, "bench_dino: unknown argument %s\n", a.c_str());
            return 2;
        }
    }
    if (!fo.weights.empty()) {
        fo.H = H, fo.W = W, fo.threads = threads, fo.reps = reps;
        return run_files(fo);
    }
    if (which != "all" && which != "r50" && which != "vit_s16") {
        std::fprintf(stderr, "bench_dino: --case must be all, r50 or vit_s16\n");
        return 2;
    }
    nlohmann::json extra;
    try {
        extra = nlohmann::json::parse(cfg);
    } catch (const std::exception&) {
        std::fprintf(stderr, "bench_dino: --config is not JSON\n");
        return 2;
    }
    BenchOpts o;
    o.H = H, o.W = W, o.threads = threads, o.reps = reps, o.ref_warmup = ref_warmup, o.ref = ref, o.ref_flops = ref_flops;
    o.tmp = tmp;
    nlohmann::json all;
    for (const char* c : {"r50", "vit_s16"}) {
        if (which != "all" && which != c) continue;
        nlohmann::json j = std::string(c) == "vit_s16" ? nlohmann::json{{"backbone", "vit"}} : nlohmann::json::object();
        j.update(extra);
        all[c] = run_case(c, j.dump(), o);
    }
    all["threads"] = threads;
    std::printf("%s\n", all.dump().c_str());
    return 0;
}
