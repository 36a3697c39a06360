#pragma once
// Golden files: self-describing safetensors files written by reference/make_golden.py.
//   tensors   : the graph's weights under their state-dict names; inputs under "in/<name>";
//               expected outputs (per stage) under "out/<name>"
//   metadata  : graph (name), config (JSON), input_shape ("N,C,H,W"), seed, tolerance (JSON:
//               {"atol","rtol","nmse", "outputs": {"<name>": {...overrides...}}})
// run_golden() builds the named graph from the config, loads its weights (all must be used),
// runs it on the inputs and compares every "out/" tensor.
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/ctx.h"
#include "pro3d/models/bev/decode.h"
#include "pro3d/models/bev/model.h"
#include "pro3d/tools/golden/compare.h"
#include "weights_io/weight_store.h"

namespace p3d {

struct GoldenCase {
    const TensorFile& file;
    WeightStore& ws;
    nlohmann::json config;
    std::map<std::string, Tensor> inputs;  // without the "in/" prefix
    bool tie_align = true;                 // GoldenOptions::tie_align
    // Reduced precision (GoldenOptions::precision not fp32): discrete selections (DINO's top-k)
    // take the reference's choice whatever the engine's scores say, so the later stages are
    // measured on the same queries; the runner notes how many slots its own choice differed in.
    bool force_selection = false;
    std::vector<std::string> notes;        // runner remarks, copied to GoldenReport::notes
    const Tensor& input(const std::string& name) const;
};

// A graph runner returns its outputs by name (without "out/"). Outputs the golden does not hold
// are ignored; golden outputs the runner does not produce fail.
using GoldenFn = std::map<std::string, Tensor> (*)(GoldenCase& c, Ctx& ctx);
struct GoldenGraph {
    const char* name;
    GoldenFn fn;
};
// One table per area, each defined in its own file (golden_*.cpp).
std::vector<GoldenGraph> golden_graphs_layers();
std::vector<GoldenGraph> golden_graphs_attention();
std::vector<GoldenGraph> golden_graphs_dino();
std::vector<GoldenGraph> golden_graphs_bev();
std::vector<GoldenGraph> golden_graphs_bevgeom();
std::vector<GoldenGraph> golden_graphs_pro3d();
std::vector<GoldenGraph> all_golden_graphs();

// Decoded boxes as golden rows [M, 11]: x y z_bottom dx dy dz yaw vx vy score label.
Tensor box_rows(const std::vector<Box3D>& boxes);
// The 3D-side taps and head outputs under the reference's names, each prefixed: height_logits,
// context, height_prob, bev, [trunk{s}, bev_neck when `trunk`], shared, task{t}.{reg,...,heatmap}.
void put_bev_taps(std::map<std::string, Tensor>& out, const std::string& prefix, const BevHeightTaps& taps,
                  const BevHeadOutputs& heads, bool trunk);

struct GoldenReport {
    std::string file, graph;
    std::vector<CompareResult> outputs;
    bool pass = false;
    std::string error;  // set when the golden could not be run at all
    std::vector<std::string> notes;  // the runner's remarks (e.g. near-tie alignment, dino)
};
struct GoldenOptions {
    bool exact = false;
    // dino: align the engine's top-k order with the reference's where they differ only by
    // near-ties (pro3d/tools/golden/golden_dino.cpp); false = compare the engine's own selection.
    bool tie_align = true;
    // When set: the engine's outputs (those the golden holds) are written to this safetensors
    // file, bit for bit (tests/isa_paths.sh compares kernel paths and builds with it).
    std::string dump;
    // The GEMM layers' precision (docs/precision.md). Not fp32: the outputs are judged by
    // reduced_precision_nmse_bound instead of the golden's fp32 tolerance.
    Precision precision = Precision::fp32;
};
// The NMSE bound a bf16 / fp16 run of a golden must meet on every output (docs/precision.md).
double reduced_precision_nmse_bound(Precision p);
// Throws InputError for a malformed or unknown file; comparison failures are in the report.
GoldenReport run_golden(const std::string& path, const GoldenOptions& opt = {});

}  // namespace p3d
