#pragma once
// DINO image preprocessing (shared with reference/p3d_ref/dino.py preprocess()):
// decode with OpenCV (BGR uint8) -> RGB -> cv2::resize INTER_LINEAR to dino_resize_hw() ->
// (x / 255 - mean) / std in float32 -> [1, 3, oh, ow].
#include <string>

#include <opencv2/core.hpp>

#include "engine/ctx.h"
#include "pro3d/models/dino/config.h"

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
// Decodes an image file to 8-bit BGR with the codecs' stderr chatter silenced; InputError naming
// the file if it is missing or undecodable.
cv::Mat read_image_quiet(const std::string& path);
DinoImage load_dino_image(const std::string& path, const DinoConfig& cfg, Ctx& ctx);
// The same from decoded 8-bit BGR pixels; `where` names the image in errors.
DinoImage preprocess_dino(const cv::Mat& bgr, const DinoConfig& cfg, Ctx& ctx, const std::string& where);

}  // namespace p3d::dino
