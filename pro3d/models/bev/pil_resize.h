#pragma once
// Pillow-compatible image resize (Pillow >= 7 default filter for RGB: BICUBIC, a = -0.5), the
// resampler BEVHeight's data pipeline used (PIL Image.resize). Reproduces Pillow's
// ImagingResample bit for bit: separable, horizontal pass then vertical pass, support scaled by
// the downscale factor (antialiasing), coefficients normalised per output pixel and quantised to
// 22-bit fixed point, intermediate rounded to uint8. Channels are independent (RGB or BGR).
#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace p3d {

class PilResizer {
  public:
    // Precomputes the coefficient tables for in_w x in_h -> out_w x out_h.
    PilResizer(int in_w, int in_h, int out_w, int out_h);
    // src: 8-bit 3-channel in_w x in_h; dst is (re)allocated once to out_w x out_h.
    void run(const cv::Mat& src, cv::Mat& dst);

  private:
    struct Axis {
        int ksize = 0;
        std::vector<int32_t> bounds;  // [out, 2]: first input index, count
        std::vector<int32_t> k;       // [out, ksize] fixed-point coefficients
    };
    static Axis coeffs(int in_size, int out_size);
    int in_w_, in_h_, out_w_, out_h_;
    Axis hx_, vy_;
    int y_first_ = 0, y_last_ = 0;  // source rows the vertical pass needs
    cv::Mat tmp_;                   // horizontal-pass result (rows y_first_ .. y_last_)
};

}  // namespace p3d
