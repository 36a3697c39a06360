#pragma once
// Pro3D prompt encoder (docs/pro3d.md "Prompt encoder"; reference/p3d_ref/pro3d_model.py
// PromptEncoder): a 2D box + class becomes three d-wide tokens [corner0, corner1, class].
//   u = (corner (+ 0.5 with half_pixel)) / (final_w, final_h);  v = (2u - 1) G  (row 0 of G * x)
//   fourier: [sin 2 pi v, cos 2 pi v] (G [2, d/2]);  linear: v (G [2, d])
//   corner tokens += corner_embed[0 | 1];  class token = class_embed[id] | (id + 1) * 1_d
// The image PE of the fusion is the same encoding of the feature grid's pixel centres.
// Weights: prefix.pe_gaussian (the frozen G, loaded, never drawn), prefix.corner_embed.weight
// [2, d], prefix.class_embed.weight [num_classes, d] (class_token "embed" only).
#include <string>

#include "engine/ctx.h"
#include "layers/pos_embed.h"
#include "pro3d/models/pro3d/config.h"
#include "weights_io/weight_store.h"

namespace p3d {

struct PromptEncoder {
    int d = 0, num_classes = 0, final_h = 0, final_w = 0;
    PromptPe pe = PromptPe::fourier;
    bool half_pixel = true;
    ClassToken class_token = ClassToken::embed;
    RandomFourierPE fourier;  // fourier: G [2, d/2]
    Tensor linear_g;          // linear:  G [2, d]
    Tensor corner_embed;      // [2, d]
    Tensor class_embed;       // [num_classes, d] (embed only)

    // The Gaussian alone (the fusion golden's weights hold no embeddings).
    void load_pe(WeightStore& ws, const std::string& prefix, int d, PromptPe pe);
    void load(WeightStore& ws, const std::string& prefix, int d, int num_classes, int final_h, int final_w,
              PromptPe pe, bool half_pixel, ClassToken class_token);
    // u [rows, 2] (x, y) in [0, 1] -> [rows, d]
    Tensor encode_unit(const Tensor& u, Ctx& ctx) const;
    // boxes [K, 4] xyxy network-input pixels, class ids [K] -> tokens [1, 3K, d]. A class id
    // outside [0, num_classes) throws InputError.
    Tensor forward(const float* boxes, const int* classes, int k, Ctx& ctx) const;
    // Image PE on the h x w grid of pixel centres u = ((j + 0.5) / w, (i + 0.5) / h), token-major
    // [1, h*w, d] (row i*w + j).
    Tensor dense_tokens(int64_t h, int64_t w, Ctx& ctx) const;
};

}  // namespace p3d
