// bench_attention: MSDeformAttn at DINO's full size (864x1536 input: levels 108x192, 54x96, 27x48,
// 14x24, N = 27552 tokens; d 256, M 8, L 4, P 4) and the decoder self-attention (900 queries,
// nn.MultiheadAttention(256, 8)), batch 1, random weights:
//   msda_enc       encoder layer's MSDeformAttn (Lq = N, 2-d refs): 4 projections + sampling core
//   msda_enc_core  the sampling core alone (ms_deform_attn_f32)
//   msda_dec       decoder cross-attention (Lq = 900, 4-d box refs, value_proj over all N tokens)
//   mha            decoder self-attention (q = k = tgt + pos, v = tgt)
// Median ms and GFLOP/s (MACs x 2; sampling counted as 5 MAC per sample and
// channel), then the same cases in PyTorch (bench/bench_attention_torch.py, same thread count,
// run by this binary; its big cases skip the warm-up: one call takes tens of seconds) and the
// speed-up. "cpu ms" is process CPU time per call: on a loaded machine it is closer to the
// uncontended cost than the wall time (with 1 thread). Last line: JSON.
//   bench_attention [--threads T] [--reps R] [--no-torch]
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <functional>
#include <map>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/common.h"
#include "engine/ctx.h"
#include "engine/kernels/deform_attn.h"
#include "engine/parallel.h"
#include "engine/simd.h"
#include "layers/attention.h"
#include "layers/deform_attn.h"

using namespace p3d;
using namespace p3d::bench;

namespace {

constexpr int64_t kD = 256, kM = 8, kL = 4, kP = 4, kQ = 900;
const int64_t kLevels[8] = {108, 192, 54, 96, 27, 48, 14, 24};

Tensor randn(const Shape& s, uint32_t seed, float sd) {
    std::mt19937 rng(seed);
    std::normal_distribution<float> nd(0.f, sd);
    Tensor t = Tensor::empty(s);
    for (int64_t i = 0; i < t.numel(); ++i) t.data()[i] = nd(rng);
    return t;
}

void init_linear(Linear& l, int64_t in, int64_t out, uint32_t seed, float scale = 1.f) {
    Tensor w = randn({out, in}, seed, scale / std::sqrt((float)in)), b = randn({out}, seed + 1, 0.1f);
    l.load_raw(w.data(), b.data(), in, out);
}

// Process CPU time (all threads) per call in ms, averaged over `reps` calls after one warm-up: on a
// loaded machine this is closer to the uncontended cost than the wall time (for 1 thread).
double cpu_ms(const std::function<void()>& fn, int reps) {
    fn();
    std::clock_t c0 = std::clock();
    for (int i = 0; i < reps; ++i) fn();
    return 1e3 * (double)(std::clock() - c0) / CLOCKS_PER_SEC / reps;
}

}  // namespace

int main(int argc, char** argv) {
    int threads = num_threads(), reps = 3;
    bool torch = true;
    for (int i = 1; i < argc; ++i) {
        if (!std::strcmp(argv[i], "--threads") && i + 1 < argc) threads = std::atoi(argv[++i]);
        else if (!std::strcmp(argv[i], "--reps") && i + 1 < argc) reps = std::atoi(argv[++i]);
        else if (!std::strcmp(argv[i], "--no-torch")) torch = false;
        else {
            std::fprintf(stderr, "usage: bench_attention [--threads T] [--reps R] [--no-torch]\n");
            return 2;
        }
    }
    if (threads < 1 || reps < 1) {
        std::fprintf(stderr, "bench_attention: --threads and --reps must be >= 1\n");
        return 2;
    }
    set_num_threads(threads);
    std::printf("%s\n", machine_line().c_str());
    std::printf("threads %d; NOTE: the machine is shared with other engineers, figures are noisy\n", threads);

    const MsdaLevels lv = MsdaLevels::from_hw(kLevels, 4);
    const int64_t N = lv.tokens();
    MSDeformAttn at;
    at.d = kD;
    at.heads = kM;
    at.levels = kL;
    at.points = kP;
    init_linear(at.sampling_offsets, kD, kM * kL * kP * 2, 1, 2.f);
    init_linear(at.attention_weights, kD, kM * kL * kP, 3);
    init_linear(at.value_proj, kD, kD, 5);
    init_linear(at.output_proj, kD, kD, 7);
    Tensor src = randn({1, N, kD}, 11, 1.f);
    Tensor ref = Tensor::empty({1, N, kL, 2});
    for (int l = 0; l < 4; ++l)
        for (int64_t i = 0; i < lv.h[l]; ++i)
            for (int64_t j = 0; j < lv.w[l]; ++j) {
                const int64_t t = lv.start[l] + i * lv.w[l] + j;
                for (int ll = 0; ll < 4; ++ll) {
                    ref.data()[(t * kL + ll) * 2] = ((float)j + 0.5f) / (float)lv.w[l];
                    ref.data()[(t * kL + ll) * 2 + 1] = ((float)i + 0.5f) / (float)lv.h[l];
                }
            }
    Tensor qdec = randn({1, kQ, kD}, 13, 1.f);
    Tensor box = Tensor::empty({1, kQ, kL, 4});
    {
        std::mt19937 rng(17);
        std::uniform_real_distribution<float> u(0.f, 1.f);
        for (int64_t q = 0; q < kQ; ++q) {
            float cx = u(rng), cy = u(rng), w = 0.02f + 0.3f * u(rng), h = 0.02f + 0.3f * u(rng);
            for (int l = 0; l < 4; ++l) {
                float* b = box.data() + (q * kL + l) * 4;
                b[0] = cx, b[1] = cy, b[2] = w, b[3] = h;
            }
        }
    }
    MultiheadAttention mha;
    mha.d = kD;
    mha.heads = kM;
    init_linear(mha.q_proj, kD, kD, 21);
    init_linear(mha.k_proj, kD, kD, 23);
    init_linear(mha.v_proj, kD, kD, 25);
    init_linear(mha.out_proj, kD, kD, 27);
    Tensor tgt = randn({kQ, 1, kD}, 31, 1.f), pos = randn({kQ, 1, kD}, 33, 1.f);

    // the core's inputs, as the layer would feed them
    Ctx ctx;
    Tensor value = at.value_proj.forward(src, ctx).clone();
    Tensor off = at.sampling_offsets.forward(src, ctx).clone();
    Tensor logits = at.attention_weights.forward(src, ctx).clone();
    Tensor core = Tensor::empty({1, N, kD});
    MsdaShape cs;
    cs.batch = 1;
    cs.lq = N;
    cs.heads = kM;
    cs.points = kP;
    cs.dh = kD / kM;
    cs.ref_dim = 2;
    cs.q_sb = N;
    cs.v_sb = N;

    const double samp = 5.0 * kM * kL * kP * (kD / kM);  // MAC per query in the core
    const double lin_enc = (double)N * kD * (3 * kD + kM * kL * kP * 3);
    const double lin_dec = (double)N * kD * kD + (double)kQ * kD * (2 * kD + kM * kL * kP * 3);
    struct Case {
        const char* name;
        double gflop;
        std::function<void()> fn;
        int warmup, reps;
        double ms = 0, cpu = 0;
    };
    const double mha_mac = 4.0 * kQ * kD * kD + 2.0 * kQ * kQ * kD;
    std::vector<Case> cases = {
        {"msda_enc", 2 * (lin_enc + N * samp) / 1e9, [&] { Tensor y = at.forward(src, ref, src, lv, nullptr, ctx); }, 1,
         reps},
        {"msda_enc_core", 2 * N * samp / 1e9,
         [&] { ms_deform_attn_f32(cs, lv, value.data(), ref.data(), off.data(), logits.data(), core.data()); }, 1, reps},
        {"msda_dec", 2 * (lin_dec + kQ * samp) / 1e9, [&] { Tensor y = at.forward(qdec, box, src, lv, nullptr, ctx); },
         1, reps},
        {"mha", 2 * mha_mac / 1e9,
         [&] {
             Tensor qk = ctx.arena.alloc(tgt.shape());
             for (int64_t i = 0; i < qk.numel(); ++i) qk.data()[i] = tgt.data()[i] + pos.data()[i];
             Tensor y = mha.forward(qk, qk, tgt, ctx, SeqLayout::seq_first);
         },
         2, reps * 3},
    };
    for (Case& c : cases) {
        c.ms = median_ms(c.fn, c.warmup, c.reps);
        c.cpu = cpu_ms(c.fn, c.reps);
    }

    std::map<std::string, double> torch_ms;
    if (torch) {
        const std::string script = source_root() + "/bench/bench_attention_torch.py";
        std::string full = reference_python() + " " + script + " --threads " + std::to_string(threads) + " --reps " +
                           std::to_string(reps) + " 2>/dev/null";
        FILE* p = popen(full.c_str(), "r");
        std::string outp;
        if (p) {
            char buf[4096];
            while (fgets(buf, sizeof buf, p)) outp += buf;
            pclose(p);
        }
        try {
            auto j = nlohmann::json::parse(outp.substr(outp.find('{')));
            for (auto& [k, v] : j.items()) torch_ms[k] = v.get<double>();
        } catch (const std::exception&) {
            std::printf("(PyTorch timing failed: '%s')\n", outp.c_str());
        }
    }
    nlohmann::json js;
    js["bench"] = "attention";
    js["threads"] = threads;
    js["isa"] = simd::kIsa;
    js["cpu"] = bench::cpu_model();
    js["tokens"] = N;
    std::printf("%-14s %10s %9s %10s %10s %8s\n", "case", "ms", "GFLOP/s", "cpu ms", "torch ms", "speedup");
    for (const Case& c : cases) {
        const double gf = c.gflop / (c.ms / 1e3);
        auto it = torch_ms.find(c.name);
        const double tm = it == torch_ms.end() ? NAN : it->second;
        std::printf("%-14s %10.2f %9.1f %10.2f %10.2f %7.2fx\n", c.name, c.ms, gf, c.cpu, tm, tm / c.ms);
        nlohmann::json e = {{"name", c.name}, {"ms", c.ms}, {"gflops", gf}, {"gflop", c.gflop}, {"cpu_ms", c.cpu}};
        if (!std::isnan(tm)) {
            e["torch_ms"] = tm;
            e["speedup"] = tm / c.ms;
        }
        js["cases"].push_back(e);
    }
    std::printf("%s\n", js.dump().c_str());
    return 0;
}
