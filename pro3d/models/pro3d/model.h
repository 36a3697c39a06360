#pragma once
// Pro3D 3D branch (docs/pro3d.md; reference/p3d_ref/pro3d_model.py Pro3D): BEVHeight's network
// with a 6-channel stem (frame + scene prior, use_prior), the 2D prompts encoded as tokens
// (pro3d/models/pro3d/prompt_encoder.h) and fused into the stride-16 map by one SAM two-way block
// (layers/two_way.h), HeightNet + lift + voxel pooling, a single-conv BEV encoder (or BEVHeight's
// trunk + FPN) and a CenterHead with the config's tasks. The shared stages are
// pro3d/models/bev/lss.h's, the same code BEVHeight runs.
//
// Forward walk (one frame, K >= 1 prompts):
//   img [1, img_in_channels, H, W] -> ImageEncoder -> F [1, d, fH, fW] -> tokens X [1, N, d]
//   dense PE P [1, N, d]; TwoWayBlock::prepare(X, P) (image-side projections, once per frame)
//   joint:      tokens [1, 3K, d] -> fusion -> F' -> lift -> BEV -> encoder -> CenterHead -> out
//   per_prompt: for each prompt k, its 3 tokens -> fusion -> F'_k -> lift -> ... -> heads_k ->
//               decode -> the top-1 box whose label is the prompt's group label (first on ties)
// K = 0: nothing to lift, nothing runs (the reference computes the image stages and returns
// no boxes).
//
// Weights: the state-dict names of docs/pro3d.md (backbone.*, prompt_encoder.*, fusion.*,
// head.bev_encoder.* | head.trunk.* + head.neck.*, head.shared_conv.*, head.task_heads.*),
// metadata graph = "pro3d", config = Pro3DConfig as JSON.
#include <memory>
#include <vector>

#include "engine/ctx.h"
#include "engine/tensor.h"
#include "pro3d/models/bev/decode.h"
#include "pro3d/models/bev/model.h"
#include "pro3d/models/pro3d/config.h"
#include "weights_io/weight_store.h"

namespace p3d {

// Stage taps of one 3D pass (goldens, debugging); filled only when a pointer is passed.
struct Pro3DTaps {
    BevHeightTaps bev;  // img_feats, img_neck (frame-level) and height_logits ... shared (the pass)
    Tensor tokens;      // [3K, d] (frame-level)
    Tensor image_pe;    // [1, d, fH, fW] (frame-level)
    Tensor fused;       // [1, d, fH, fW]
    Tensor bev_enc;     // [1, bev_conv_out, Y, X] (single_conv only)
};

// One per_prompt pass: its taps (optional), head outputs and all decoded boxes.
struct Pro3DPass {
    Pro3DTaps taps;
    BevHeadOutputs heads;
    std::vector<Box3D> boxes;
};

// A kept per_prompt box and the prompt it was lifted from.
struct Pro3DPromptBox {
    Box3D box;
    int prompt = -1;
};

struct Pro3DModelImpl;

class Pro3DModel {
  public:
    Pro3DModel();
    ~Pro3DModel();
    Pro3DModel(Pro3DModel&&) noexcept;
    Pro3DModel& operator=(Pro3DModel&&) noexcept;

    // Reads every tensor with its shape checked, packs, checks the LSSFPN buffers; does not call
    // ws.check_all_used().
    void load(WeightStore& ws, const Pro3DConfig& cfg);
    // Config from the file's metadata (graph must be "pro3d"), load, check_all_used.
    void load(WeightStore& ws);
    const Pro3DConfig& config() const;

    // The network input [1, img_in_channels, H, W] from a preprocessed frame [1, 3, H, W] and its
    // preprocessed scene prior (or null). A use_prior model without a prior, or a model without
    // use_prior given one, throws InputError.
    Tensor image_input(const Tensor& frame, const Tensor* prior, Ctx& ctx) const;

    // Joint mode (any fusion_mode config can run it). img from image_input; cam_vec [1, 27];
    // plan the camera's frustum table; boxes_net_px [K, 4] xyxy in network-input pixels (the 2D
    // detector's boxes mapped through the frame's ida); classes [K] prompt class ids. Writes the
    // head outputs into `out` (reused across frames: no allocation after the first frame for a
    // fixed K). K = 0: out.num_tasks = 0 and out.tasks emptied, nothing runs.
    void forward(const Tensor& img, const Tensor& cam_vec, const FrustumPlan& plan, const float* boxes_net_px,
                 const int* classes, int K, Ctx& ctx, BevHeadOutputs& out, Pro3DTaps* taps = nullptr) const;

    // Per-prompt mode: one fusion + 3D pass per prompt (image stages and image-side fusion
    // projections once). `kept` gets, in prompt order, each prompt's top-1 box of its group
    // label (prompts without one are left out: unlifted). passes (optional) gets every pass's
    // head outputs and decoded boxes (and taps when want_taps); frame_taps the frame-level taps.
    // work (optional, used when passes is null): the passes' head outputs and decoded boxes,
    // reused across frames, so that after the first frame a call makes no heap allocation.
    void forward_per_prompt(const Tensor& img, const Tensor& cam_vec, const FrustumPlan& plan,
                            const float* boxes_net_px, const int* classes, int K, Ctx& ctx, BoxDecoder& decoder,
                            std::vector<Pro3DPromptBox>& kept, std::vector<Pro3DPass>* passes = nullptr,
                            bool want_taps = false, Pro3DTaps* frame_taps = nullptr, Pro3DPass* work = nullptr) const;

    // Stages (same code as forward), for goldens and benches.
    // img -> the fusion's image tokens X [1, N, d]; taps: img_feats, img_neck
    Tensor forward_image(const Tensor& img, Ctx& ctx, Pro3DTaps* taps = nullptr) const;
    // F' [1, d, fH, fW] (moved in) -> head outputs; taps: height_logits .. shared, bev_enc
    void forward_3d(Tensor fused, const Tensor& cam_vec, const FrustumPlan& plan, Ctx& ctx, BevHeadOutputs& out,
                    Pro3DTaps* taps = nullptr) const;

  private:
    std::unique_ptr<Pro3DModelImpl> impl_;
};

}  // namespace p3d
