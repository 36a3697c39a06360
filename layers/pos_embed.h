#pragma once
// Positional encodings (computed in float32, outputs from the arena):
//  * SinePosEmbed: DETR-family 2-d sine encoding from a padding mask -> [B, 2F, H, W], channels
//    0..F-1 = y, F..2F-1 = x, each interleaved [sin f0, cos f1, sin f2, cos f3, ...] (pair 2m, 2m+1
//    shares the frequency T^(2m/F)). dino(): T = 20, no offset; deformable(): T = 10000, -0.5 offset.
//  * query_sine_embed: DINO's gen_sineembed_for_position for the decoder queries, order (y, x, w, h).
//  * RandomFourierPE: SAM's PositionEmbeddingRandom with its frozen Gaussian matrix [2, F].
#include <cstdint>
#include <string>

#include "engine/ctx.h"
#include "weights_io/weight_store.h"

namespace p3d {

struct SinePosEmbed {
    int64_t num_feats = 128;  // F per axis
    float temperature_h = 20.f, temperature_w = 20.f;
    bool normalize = true;
    float scale = 6.283185307179586f;  // 2 pi
    float offset = 0.f;                // subtracted from the cumsum before normalising (-0.5 -> 0.5)
    float eps = 1e-6f;

    static SinePosEmbed dino();        // PositionEmbeddingSineHW(128, 20, 20, normalize=True)
    static SinePosEmbed deformable();  // PositionEmbeddingSine(128, 10000, normalize=True), (y - 0.5)

    // mask [B, H, W], nonzero = padding; null = no padding (then b, h, w give the size).
    // -> [B, 2F, H, W]
    Tensor forward(const Tensor* mask, int64_t b, int64_t h, int64_t w, Ctx& ctx) const;
};

// pos [..., 2] (x, y) or [..., 4] (x, y, w, h) in [0, 1] -> [..., 2F] (y, x) or [..., 4F] (y, x, w, h);
// e_c[k] = c * 2pi / T^(2 floor(k/2) / F), interleaved sin/cos. DINO: F = 128, T = 10000.
Tensor query_sine_embed(const Tensor& pos, Ctx& ctx, int64_t num_feats = 128, float temperature = 10000.f);

struct RandomFourierPE {
    int64_t feats = 0;  // F; the encoding has 2F channels
    Tensor gauss;       // [2, F] positional_encoding_gaussian_matrix (row 0 multiplies x)

    // Reads `name` [2, F] (e.g. "prompt_encoder.pe_layer.positional_encoding_gaussian_matrix").
    void load(WeightStore& ws, const std::string& name, int64_t feats);
    // u [..., 2] (x, y) in [0, 1] -> [..., 2F] = [sin(2pi (2u-1) G), cos(2pi (2u-1) G)]
    Tensor encode_unit(const Tensor& u, Ctx& ctx) const;
    // coords [..., 2] pixels (x, y), normalised by the image size (x / img_w, y / img_h) first.
    Tensor encode_coords(const Tensor& coords, float img_h, float img_w, Ctx& ctx) const;
    // Dense grid encoding (get_dense_pe): u = ((j + 0.5) / w, (i + 0.5) / h) -> [1, 2F, h, w]
    Tensor dense(int64_t h, int64_t w, Ctx& ctx) const;
};

}  // namespace p3d
