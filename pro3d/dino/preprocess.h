#pragma once
// DINO image preprocessing (shared with reference/p3d_ref/dino.py preprocess()):
// decode with OpenCV (BGR uint8) -> RGB -> cv2::resize INTER_LINEAR to dino_resize_hw() ->
// (x / 255 - mean) / std in float32 -> [1, 3, oh, ow].
#include <string>

#include "engine/ctx.h"
#include "pro3d/dino/config.h"

namespace p3d::dino {

// DINO's get_size_with_aspect_ratio: shorter side `short_side`, longer side capped at max_size
// (<= 0: no cap). Returns (oh, ow).
void dino_resize_hw(int h, int w, int short_side, int max_size, int& oh, int& ow);

struct DinoImage {
    Tensor x;             // [1, 3, oh, ow] normalised, from ctx.arena
    int orig_h = 0, orig_w = 0;
};

// Reads and decodes `path`; throws InputError naming the file if it is missing, not an image,
// or not 3/4-channel 8-bit (grayscale images are expanded to 3 channels).
DinoImage load_dino_image(const std::string& path, const DinoConfig& cfg, Ctx& ctx);

}  // namespace p3d::dino
