#pragma once
// DINO image preprocessing (the same as reference/p3d_ref/dino.py preprocess()):
// decode with OpenCV (BGR uint8, pixels as stored: EXIF orientation ignored unless asked for, as
// PIL's Image.open) -> RGB -> resize to dino_resize_hw() with cfg.resize ("pil_bilinear":
// Pillow-exact antialiased bilinear, pro3d/models/data/pil_resize.h; "cv_linear": cv::resize
// INTER_LINEAR) -> (x / 255 - mean) / std in float32 -> [1, 3, oh, ow].
#include <memory>
#include <string>

#include <opencv2/core.hpp>

#include "engine/ctx.h"
#include "pro3d/models/data/pil_resize.h"
#include "pro3d/models/dino/config.h"

namespace p3d::dino {

// DINO's get_size_with_aspect_ratio: shorter side `short_side`, longer side capped at max_size
// (<= 0: no cap). Returns (oh, ow).
void dino_resize_hw(int h, int w, int short_side, int max_size, int& oh, int& ow);

struct DinoImage {
    Tensor x;             // [1, 3, oh, ow] normalised, from ctx.arena
    int orig_h = 0, orig_w = 0;
};

// Decodes an image file to 8-bit BGR (grayscale expanded to 3 channels) with the codecs' stderr
// chatter silenced; InputError naming the file if it is missing or undecodable. exif_rotate:
// apply a JPEG's EXIF Orientation tag (cv::imread's default); false (default) = pixels as stored,
// as PIL's Image.open(...).convert("RGB") in DINO's and BEVHeight's pipelines.
cv::Mat read_image_quiet(const std::string& path, bool exif_rotate = false);
DinoImage load_dino_image(const std::string& path, const DinoConfig& cfg, Ctx& ctx, bool exif_rotate = false);
// The same from decoded 8-bit BGR pixels; `where` names the image in errors.
DinoImage preprocess_dino(const cv::Mat& bgr, const DinoConfig& cfg, Ctx& ctx, const std::string& where);

// preprocess_dino with its state kept across frames (one per detector instance): the resizer's
// coefficient tables for the last frame size and the resized image's buffer, so a frame of a
// size already seen makes no heap allocation. The resize runs on the BGR pixels (channels are
// independent in both resizers) and the normalisation reads them in RGB order: the same values
// as resizing the RGB image.
class DinoPreprocessor {
  public:
    DinoImage run(const cv::Mat& bgr, const DinoConfig& cfg, Ctx& ctx, const std::string& where);

  private:
    std::unique_ptr<PilResizer> pil_;
    cv::Mat resized_;
};

}  // namespace p3d::dino
