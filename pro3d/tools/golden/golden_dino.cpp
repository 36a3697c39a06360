// Golden-graph runners for the dino area (reference/p3d_ref/graphs/dino.py).
#include "pro3d/models/dino/dino_model.h"
#include "pro3d/tools/golden/golden.h"

namespace p3d {

namespace {

// "dino": the whole detector; outputs = every stage tap + dets [1, K, 6] in pixels of in/orig_hw.
std::map<std::string, Tensor> run_dino(GoldenCase& c, Ctx& ctx) {
    dino::DinoConfig cfg = dino::DinoConfig::from_json(c.config, c.file.path());
    dino::DinoModel m;
    m.load(c.ws, cfg);
    const Tensor& x = c.input("image");
    const Tensor& hw = c.input("orig_hw");
    if (hw.numel() != 2) throw_input(c.file.path(), ": in/orig_hw must hold (h, w) of one image");
    dino::DinoTaps taps;
    dino::DinoOutput out = m.forward(x, ctx, &taps);
    Tensor dets = m.post_process(out, hw.data()[0], hw.data()[1], ctx);
    taps["dets"] = dets.reshape({1, dets.dim(0), 6});
    return std::map<std::string, Tensor>(taps.begin(), taps.end());
}

}  // namespace

std::vector<GoldenGraph> golden_graphs_dino() { return {{"dino", run_dino}}; }

}  // namespace p3d
