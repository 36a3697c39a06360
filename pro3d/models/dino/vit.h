#pragma once
// ViT backbone + SimpleFeaturePyramid for DINO (config "backbone": "vit"; reference
// reference/p3d_ref/vit.py, spec dino_sam.md A.15, docs/dino.md "ViT backbone"):
//   patch embed (Conv p x p, stride p) -> tokens [gh*gw, D] + absolute pos embed (pretrained
//   G x G table, bicubic to the frame's grid unless equal) [+ cls token] -> depth x pre-norm block
//   (LN, global MHSA with packed qkv, proj, residual; LN, fc1, GELU, fc2, residual) [-> LN]
//   -> last_feat [1, D, gh, gw] -> one pyramid branch per scale factor (x4: ConvT, cLN, GELU,
//   ConvT; x2: ConvT; x1: -; x0.5: MaxPool 2) + Conv1x1 + cLN + Conv3x3 + cLN -> [+ p6 =
//   max_pool(p_last, 1, 2)]. cLN = LayerNorm over channels (eps 1e-6, also the ViT's).
// Weights under `prefix` (backbone.0): net.patch_embed.proj, net.pos_embed, net.cls_token,
// net.blocks.{i}.{norm1,attn.qkv,attn.proj,norm2,mlp.fc1,mlp.fc2}, net.norm, simfp_{s}.{j}.
#include <map>
#include <string>
#include <vector>

#include "engine/ctx.h"
#include "layers/conv.h"
#include "layers/conv_transpose.h"
#include "layers/linear.h"
#include "layers/norm.h"
#include "pro3d/models/dino/config.h"
#include "weights_io/weight_store.h"

namespace p3d::dino {

// F.interpolate(table as [1, D, G, G], size=(gh, gw), mode="bicubic", align_corners=False) in
// token-major layout: table [G*G, D] -> out [gh*gw, D] (A = -0.75, source index s = (o + .5) * G / n - .5,
// taps clamped to the border).
void pos_bicubic_f32(int64_t G, int64_t D, const float* table, int64_t gh, int64_t gw, float* out);
// Naive twin (double accumulation, 16 taps summed directly).
void pos_bicubic_f32_ref(int64_t G, int64_t D, const float* table, int64_t gh, int64_t gw, float* out);

struct VitBlock {
    LayerNorm norm1, norm2;
    Linear qkv, proj, fc1, fc2;  // qkv: D -> 3D ([q | k | v], heads head-major in each)
};

struct SfpBranch {
    float scale = 1.f;
    int stage = 4;                 // simfp_{stage}: log2(patch / scale)
    ConvTranspose2d up1, up2;      // x4: up1, up2; x2: up1
    LayerNorm up_ln;               // x4: between up1 and up2 (then GELU)
    Conv2d c1, c3;                 // 1x1 (-> sfp_channels), 3x3 p1, no bias
    LayerNorm ln1, ln3;            // channel LNs after c1, c3
};

struct VitBackbone {
    VitConfig cfg;
    Conv2d patch_embed;            // [D, 3, p, p] + bias
    Tensor pos_embed;              // [1 + G*G, D] (row 0: cls slot)
    Tensor cls_token;              // [D] (use_cls_token only)
    std::vector<VitBlock> blocks;
    LayerNorm norm;                // final_norm only
    std::vector<SfpBranch> sfp;

    // Reads every tensor under prefix (shapes checked against cfg).
    void load(WeightStore& ws, const std::string& prefix, const VitConfig& c);
    int out_channels() const { return cfg.sfp_channels; }
    // x [1, 3, H, W], H and W multiples of the patch (else InputError) -> out[0..levels) maps
    // [1, sfp_channels, H_l, W_l], finest first. taps (optional): vit_pos [1, gh*gw, D], vit_out.
    void forward(const Tensor& x, Ctx& ctx, Tensor* out, std::map<std::string, Tensor>* taps = nullptr) const;
};

}  // namespace p3d::dino
