// Golden-graph runners for the dino area (reference/p3d_ref/graphs/dino.py).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "pro3d/models/dino/dino_model.h"
#include "pro3d/tools/golden/golden.h"

namespace p3d {

namespace {

// Near-tie rule of the two-stage top-k (docs/dino.md, "Near-tied encoder scores"): the
// reference's selection `ref` (its order) is accepted for the engine iff it is a descending
// top-Q of the ENGINE's scores up to tie_tol: (a) Q distinct valid tokens; (b) no later token
// scores more than tie_tol above an earlier one; (c) no unselected token scores more than
// tie_tol above the lowest selected one. Then the engine runs its decoder with the reference's
// order, so slots and learned query embeddings line up and every downstream output is compared
// at the usual tolerances. Otherwise the engine keeps its own selection (and "topk_idx" fails).
struct TieResult {
    bool ok = false;
    int64_t moved = 0;     // slots where the engine's own order differs from the reference's
    double worst = 0;      // largest score inversion / boundary excess accepted (<= tie_tol)
    std::string why;       // set when !ok
};

TieResult check_near_ties(int64_t N, const float* s, int64_t Q, const int32_t* eng, const std::vector<int32_t>& ref,
                          double tie_tol) {
    TieResult r;
    if ((int64_t)ref.size() != Q) {
        r.why = "the reference selected " + std::to_string(ref.size()) + " queries, the engine " + std::to_string(Q);
        return r;
    }
    std::vector<uint8_t> in(N, 0);
    for (int64_t q = 0; q < Q; ++q) {
        if (ref[q] < 0 || ref[q] >= N || in[ref[q]]) {
            r.why = "reference index " + std::to_string(ref[q]) + " is out of range or repeated";
            return r;
        }
        in[ref[q]] = 1;
    }
    char buf[256];
    double later_max = -INFINITY;  // (b): max engine score over slots after q
    for (int64_t q = Q - 1; q >= 0; --q) {
        const double v = s[ref[q]];
        if (later_max - v > r.worst) r.worst = later_max - v;
        if (later_max - v > tie_tol) {
            std::snprintf(buf, sizeof buf, "slot %lld (token %d, engine score %.9g) is below a later slot by %.3g > tie_tol %.3g",
                          (long long)q, ref[q], v, later_max - v, tie_tol);
            r.why = buf;
            return r;
        }
        later_max = std::max(later_max, v);
    }
    double sel_min = INFINITY;
    for (int64_t q = 0; q < Q; ++q) sel_min = std::min(sel_min, (double)s[ref[q]]);
    for (int64_t t = 0; t < N; ++t) {
        if (in[t]) continue;
        const double ex = (double)s[t] - sel_min;
        if (ex > r.worst) r.worst = ex;
        if (ex > tie_tol) {
            std::snprintf(buf, sizeof buf, "unselected token %lld (engine score %.9g) is above the lowest selected by %.3g > tie_tol %.3g",
                          (long long)t, (double)s[t], ex, tie_tol);
            r.why = buf;
            return r;
        }
    }
    for (int64_t q = 0; q < Q; ++q) r.moved += eng[q] != ref[q];
    r.ok = true;
    return r;
}

// "dino": the whole detector; outputs = every stage tap + dets [1, K, 6] in pixels of in/orig_hw.
// With out/topk_idx in the golden (and c.tie_align), the near-tie rule above aligns the engine's
// query order with the reference's; out/topk_idx is then compared exactly.
std::map<std::string, Tensor> run_dino(GoldenCase& c, Ctx& ctx) {
    dino::DinoConfig cfg = dino::DinoConfig::from_json(c.config, c.file.path());
    dino::DinoModel m;
    m.load(c.ws, cfg);
    const Tensor& x = c.input("image");
    const Tensor& hw = c.input("orig_hw");
    if (hw.numel() != 2) throw_input(c.file.path(), ": in/orig_hw must hold (h, w) of one image");
    std::vector<int32_t> ref;
    double tie_tol = 0;
    if (const TensorInfo* ti = c.file.find("out/topk_idx"); ti && c.tie_align) {
        for (int64_t v : c.file.read_i64(*ti)) ref.push_back((int32_t)v);
        const nlohmann::json tol = nlohmann::json::parse(c.file.meta("tolerance"));
        if (!tol.contains("outputs") || !tol["outputs"].contains("topk_idx") ||
            !tol["outputs"]["topk_idx"].contains("tie_tol"))
            throw_input(c.file.path(), ": has out/topk_idx but no tolerance outputs.topk_idx.tie_tol");
        tie_tol = tol["outputs"]["topk_idx"]["tie_tol"].get<double>();
    }
    dino::DinoModel::TopkHook hook = [&](int64_t N, const float* score, int64_t Q, int32_t* idx) {
        TieResult r = check_near_ties(N, score, Q, idx, ref, tie_tol);
        char buf[200];
        if (c.force_selection) {
            int64_t differ = 0;
            for (int64_t q = 0; q < Q; ++q) differ += idx[q] != ref[q];
            std::snprintf(buf, sizeof buf, "top-k: the reference's selection is used (reduced precision); the engine's own "
                          "differs in %lld of %lld slots (%s)", (long long)differ, (long long)Q,
                          r.ok ? "ties or near-ties only" : "beyond tie_tol");
            c.notes.push_back(buf);
            std::copy(ref.begin(), ref.end(), idx);
            return;
        }
        if (!r.ok) {
            c.notes.push_back("top-k: not aligned to the reference (" + r.why + ")");
            return;
        }
        std::snprintf(buf, sizeof buf, "top-k: %lld of %lld slots re-ordered to the reference's (ties or near-ties, largest gap %.3g <= tie_tol %.3g)",
                      (long long)r.moved, (long long)Q, r.worst, tie_tol);
        if (r.moved) c.notes.push_back(buf);
        std::copy(ref.begin(), ref.end(), idx);
    };
    dino::DinoTaps taps;
    dino::DinoOutput out = m.forward(x, ctx, &taps, ref.empty() ? nullptr : &hook);
    Tensor dets = m.post_process(out, hw.data()[0], hw.data()[1], ctx);
    taps["dets"] = dets.reshape({1, dets.dim(0), 6});
    // the engine's scores of the selection it used (the reference's: its scores of its selection)
    const Tensor& ti = taps.at("topk_idx");
    const Tensor& sc = taps.at("enc_class_max");
    Tensor ts = Tensor::empty(ti.shape());
    for (int64_t q = 0; q < ti.numel(); ++q) ts.data()[q] = sc.data()[(int64_t)ti.data()[q]];
    taps["topk_scores"] = ts;
    return std::map<std::string, Tensor>(taps.begin(), taps.end());
}

// "dino_vit_backbone": the ViT + SimpleFeaturePyramid alone (weights under backbone.0.*);
// outputs vit_pos, vit_out, p{l}.
std::map<std::string, Tensor> run_vit_backbone(GoldenCase& c, Ctx& ctx) {
    dino::VitBackbone b;
    b.load(c.ws, "backbone.0", dino::VitConfig::from_json(c.config, c.file.path()));
    std::map<std::string, Tensor> taps;
    Tensor out[8];
    b.forward(c.input("image"), ctx, out, &taps);
    for (int l = 0; l < b.cfg.levels(); ++l) taps["p" + std::to_string(l)] = out[l];
    return taps;
}

}  // namespace

std::vector<GoldenGraph> golden_graphs_dino() {
    return {{"dino", run_dino}, {"dino_vit", run_dino}, {"dino_vit_backbone", run_vit_backbone}};
}

}  // namespace p3d
