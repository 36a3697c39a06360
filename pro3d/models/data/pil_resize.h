#pragma once
// Pillow-compatible image resize: reproduces Pillow's ImagingResample (its C resampler) bit
// for bit for 8-bit images with the two filters the project's upstream pipelines use:
//   PilFilter::Bilinear  support 1, triangle          (DINO: torchvision F.resize on a PIL image)
//   PilFilter::Bicubic   support 2, cubic a = -0.5    (BEVHeight: PIL Image.resize default filter)
// Separable, horizontal pass then vertical pass (a pass whose size does not change is skipped),
// support scaled by the downscale factor (antialiasing), coefficients normalised per output pixel
// and quantised to 22-bit fixed point (PRECISION_BITS = 32 - 8 - 2) with Pillow's rounding, the
// intermediate image rounded and clipped to uint8. Channels are independent (RGB or BGR).
// Used by pro3d/models/bev/preprocess.cpp and pro3d/models/dino/preprocess.cpp.
#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace p3d {

enum class PilFilter { Bilinear, Bicubic };

class PilResizer {
  public:
    // Precomputes the coefficient tables for in_w x in_h -> out_w x out_h.
    PilResizer(int in_w, int in_h, int out_w, int out_h, PilFilter filter = PilFilter::Bicubic);
    // src: 8-bit 3-channel in_w x in_h; dst is (re)allocated once to out_w x out_h.
    void run(const cv::Mat& src, cv::Mat& dst);
    int in_w() const { return in_w_; }
    int in_h() const { return in_h_; }
    int out_w() const { return out_w_; }
    int out_h() const { return out_h_; }

  private:
    struct Axis {
        int ksize = 0;
        std::vector<int32_t> bounds;  // [out, 2]: first input index, count
        std::vector<int32_t> k;       // [out, ksize] fixed-point coefficients
    };
    static Axis coeffs(int in_size, int out_size, PilFilter filter);
    int in_w_, in_h_, out_w_, out_h_;
    Axis hx_, vy_;
    int y_first_ = 0, y_last_ = 0;  // source rows the vertical pass needs
    cv::Mat tmp_;                   // horizontal-pass result (rows y_first_ .. y_last_)
};

// One-shot convenience: resizes 8-bit 3-channel `src` to out_w x out_h.
cv::Mat pil_resize(const cv::Mat& src, int out_w, int out_h, PilFilter filter);

}  // namespace p3d
