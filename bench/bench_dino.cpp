// bench_dino: DINO 4-scale (random weights) at 864x1536 by default, two cases: "r50" (ResNet-50)
// and "vit_s16" (ViT-S/16 + SimpleFeaturePyramid, config {"backbone": "vit"}), per stage (backbone,
// neck, encoder, query selection, decoder, post-process): median ms, GFLOP, GFLOP/s, for the
// engine and - in the same run - the PyTorch reference (bench/bench_dino_ref.py, which also
// writes the weights and the input), and the reference/engine time ratio.
// Usage: bench_dino [--case all|r50|vit_s16] [--h 864] [--w 1536] [--threads 2] [--reps 2]
//                   [--config JSON] [--no-ref] [--no-ref-flops] [--ref-warmup 1] [--tmp DIR]
// (--config is merged over each case's config; --no-ref-flops with --no-ref: no reference forward
// at all, GFLOP reported as 0)
// (the reference counts FLOPs with hooks during its first run; --ref-warmup 0 saves a forward on
// a slow machine, the engine always runs one warm-up frame)
// The machine is shared: note the load average printed with the figures.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/common.h"
#include "engine/parallel.h"
#include "pro3d/models/dino/dino_model.h"

using namespace p3d;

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

int main(int argc, char** argv) {
    int H = 864, W = 1536, threads = 2, reps = 2, ref_warmup = 1;
    bool ref = true, ref_flops = true;
    std::string cfg = "{}", tmp = "/tmp", which = "all";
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
        else {
            std::fprintf(stderr, "bench_dino: unknown argument %s\n", a.c_str());
            return 2;
        }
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
