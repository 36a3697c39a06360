#pragma once
// DINO 4-scale detector (IDEA-Research/DINO, inference), from an engine weights file written by
// reference/export.py --dino or by make_golden (parameter names = the released state dict).
// Graph (docs/dino.md, "Graph as implemented"):
//   ResNet body -> C_s for s in return_interm_indices (or ViT + SimpleFeaturePyramid levels,
//   vit.h) -> input_proj (1x1 conv + GN; extra levels:
//   3x3 s2 conv + GN on raw C_last, then on the previous projection) -> tokens [N, d] + sine PE
//   (T = pe_temperature) + level_embed -> encoder (post-norm MSDeformAttn + FFN) -> memory ->
//   two-stage query selection (exact logit proposals, +inf at border proposals, zeroed memory,
//   enc_output + LN, enc heads, top-k over the max class logit) -> decoder (query pos from the
//   box sine, SA, deformable CA, FFN, iterative refinement, eps 1e-3) -> shared class / bbox heads.
// One image per call, no padding (mask all false, valid ratios 1): docs/dino.md [U] decisions.
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "engine/ctx.h"
#include "layers/attention.h"
#include "layers/conv.h"
#include "layers/deform_attn.h"
#include "layers/linear.h"
#include "layers/norm.h"
#include "layers/pos_embed.h"
#include "layers/resnet.h"
#include "pro3d/models/dino/config.h"
#include "pro3d/models/dino/vit.h"
#include "weights_io/weight_store.h"

namespace p3d::dino {

struct Mlp {  // DINO's MLP: Linear layers with ReLU between (not after the last)
    std::vector<Linear> layers;
    void load(WeightStore& ws, const std::string& prefix, int64_t in, int64_t hidden, int64_t out, int n);
    Tensor forward(const Tensor& x, Ctx& ctx) const;  // x [rows, in] -> [rows, out]
};

struct EncoderLayer {
    MSDeformAttn self_attn;
    LayerNorm norm1, norm2;
    Linear linear1, linear2;  // d -> ffn (ReLU fused), ffn -> d
};

struct DecoderLayer {
    MSDeformAttn cross_attn;
    MultiheadAttention self_attn;
    LayerNorm norm1, norm2, norm3;
    Linear linear1, linear2;
};

struct DinoOutput {
    Tensor logits;  // [Q, num_classes] last decoder layer
    Tensor boxes;   // [Q, 4] cxcywh in [0, 1] of the network input
};

// Optional per-stage outputs (golden names of reference/p3d_ref/graphs/dino.py, batch dim 1 kept).
using DinoTaps = std::map<std::string, Tensor>;

struct DinoModel {
    DinoConfig cfg;
    ResNet backbone;                 // backbone.0.body.* (backbone "resnet")
    VitBackbone vit;                 // backbone.0.{net,simfp_*}.* (backbone "vit", vit.h)
    std::vector<Conv2d> proj_conv;   // input_proj.{l}.0: [d, C_l, 1, 1] or [d, C_in, 3, 3] (s2)
    std::vector<GroupNorm> proj_gn;  // input_proj.{l}.1
    SinePosEmbed pe;
    Tensor level_embed;              // [L, d]
    std::vector<EncoderLayer> enc;
    Linear enc_output;               // d -> d
    LayerNorm enc_output_norm;
    Linear enc_class;                // transformer.enc_out_class_embed: d -> C
    Mlp enc_bbox;                    // transformer.enc_out_bbox_embed: d -> d -> d -> 4
    Tensor tgt_embed;                // [Q, d]
    std::vector<DecoderLayer> dec;
    LayerNorm dec_norm;
    Mlp ref_point_head;              // 2d -> d -> d
    Linear class_embed;              // shared by all decoder layers: d -> C
    Mlp bbox_embed;                  // shared: d -> d -> d -> 4

    // Reads every tensor (shapes checked), accepts the duplicated shared heads (checked equal),
    // skips label_enc.weight (DN only). Call ws.check_all_used() afterwards.
    void load(WeightStore& ws, const DinoConfig& c);
    // Called by the two-stage query selection with the encoder scores [N] (max class logit per
    // token) and the engine's top-k idx [Q] (descending score, ties to the lower index); it may
    // rewrite idx. Only the golden runner uses it (pro3d/tools/golden/golden_dino.cpp: aligns the
    // engine's order with the reference's where they differ only by near-ties, docs/dino.md).
    using TopkHook = std::function<void(int64_t N, const float* score, int64_t Q, int32_t* idx)>;
    // x [1, 3, H, W] normalised image. taps: optional stage outputs (+ "topk_idx" [1, Q], the
    // selection used, as float). topk_hook: see TopkHook.
    DinoOutput forward(const Tensor& x, Ctx& ctx, DinoTaps* taps = nullptr, const TopkHook* topk_hook = nullptr) const;
    // Detections [num_select, 6] (x0, y0, x1, y1, score, label) in pixels of an image of
    // orig_h x orig_w (the boxes are relative, so the original image size is the one to use).
    Tensor post_process(const DinoOutput& out, float orig_h, float orig_w, Ctx& ctx) const;

  private:
    Tensor encoder(const Tensor& src, const Tensor& pos, const MsdaLevels& lv, Ctx& ctx) const;
    Tensor select_queries(const Tensor& memory, const MsdaLevels& lv, Ctx& ctx, DinoTaps* taps,
                          const TopkHook* topk_hook) const;
    DinoOutput decoder(const Tensor& memory, const Tensor& ref_unsig, const MsdaLevels& lv, Ctx& ctx,
                       DinoTaps* taps) const;
};

}  // namespace p3d::dino
