#pragma once
// Image preprocessing of BEVHeight (docs/bevheight-io.md, "2. Preprocessing") with OpenCV:
//   resize the image to resize_dims (test-time ida: resize = max(final_h/src_h, final_w/src_w)),
//   crop to final_dim (zero padding outside), normalise (x - mean) / std per channel, HWC -> CHW.
// Channel order: with bgr_quirk (ON for released checkpoints) the network sees (B, G, R) with
// channel 0 normalised by mean[0]/std[0] (mmcv imnormalize(to_rgb=True) applied to an RGB array);
// without it, (R, G, B). Resize: "pil_bicubic" (default) reproduces PIL's Image.resize bit for bit
// (pro3d/models/data/pil_resize.h), i.e. BEVHeight's own pipeline; the OpenCV filters are faster
// alternatives (docs/bevheight-io.md measures how far they are from PIL).
#include <array>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "pro3d/models/data/pil_resize.h"
#include "pro3d/models/data/camera.h"

namespace p3d {

struct PreprocessConfig {
    int src_w = 1920, src_h = 1080;          // image size the config assumes (H, W of ida_aug_conf)
    int final_w = 1536, final_h = 864;        // network input
    std::array<double, 2> bot_pct_lim{0.0, 0.0};
    std::array<float, 3> mean{123.675f, 116.28f, 103.53f};
    std::array<float, 3> std{58.395f, 57.12f, 57.375f};
    bool bgr_quirk = true;
    std::string interp = "pil_bicubic";       // "pil_bicubic" | cv2: "cubic" | "linear" | "area" | "nearest"

    // Keys: src_dim [H, W], final_dim [H, W], bot_pct_lim, mean, std, bgr_quirk, interp.
    static PreprocessConfig from_json(const nlohmann::json& j, const std::string& where);
    nlohmann::json to_json() const;
    void validate(const std::string& where) const;
};

// One value of mmcv's imnormalize: cv2.subtract then cv2.multiply with float64 scalars, each
// computed in double and rounded to float32 (as OpenCV does for a float32 array and a float64
// scalar). mean = float64(mean_f32), stdinv = 1 / float64(std_f32).
inline float bev_normalize(float v, double mean, double stdinv) {
    const float d = (float)((double)v - mean);
    return (float)((double)d * stdinv);
}

// The test-time image augmentation (no flip, no rotation).
struct ImageAug {
    double resize = 1;
    int resize_w = 0, resize_h = 0;       // resize_dims
    int crop_x0 = 0, crop_y0 = 0;          // crop box (x0, y0, x0 + final_w, y0 + final_h)
    Mat4 ida{};                            // [resize 0 0 -x0; 0 resize 0 -y0; 0 0 1 0; 0 0 0 1]
};
ImageAug test_time_aug(const PreprocessConfig& cfg);

// Reads an image file as 8-bit BGR; InputError if missing or undecodable. exif_rotate: apply a
// JPEG's EXIF Orientation tag (cv::imread's default); false (default) = pixels as stored, as
// PIL's Image.open(...).convert("RGB") in BEVHeight's pipeline.
cv::Mat read_image_bgr(const std::string& path, bool exif_rotate = false);
// Encodes by the path's extension (.png, .jpg, ...) and writes durably (weights_io/atomic_file.h);
// InputError naming the file for an unknown extension or a failed write.
void write_image_file(const std::string& path, const cv::Mat& img);

// Keeps its intermediate images, so after the first frame it does not allocate.
class Preprocessor {
  public:
    explicit Preprocessor(const PreprocessConfig& cfg);
    const PreprocessConfig& config() const { return cfg_; }
    const ImageAug& aug() const { return aug_; }
    // bgr: 8-bit, 3 channels, src_w x src_h (InputError naming `where` otherwise).
    // out: [3, final_h, final_w] float32.
    void run(const cv::Mat& bgr, float* out, const std::string& where = "image");

  private:
    PreprocessConfig cfg_;
    ImageAug aug_;
    cv::Mat resized_;
    std::shared_ptr<PilResizer> pil_;  // set for interp "pil_bicubic"
};

}  // namespace p3d
