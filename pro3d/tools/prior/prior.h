#pragma once
// Scene prior of a fixed roadside camera (paper §3 "Scene prior"): the empty background, built
// from many frames of the camera.
//  * mask-mean (the paper's method): each frame's objects are masked by their 2D boxes; every
//    pixel is the mean of its unmasked values over all frames. Pixels that are masked in every
//    frame are filled from the per-pixel temporal median of the frame sample below.
//  * median: the per-pixel, per-channel temporal median, no detector needed.
// Both keep a bounded, evenly spaced sample of the frames for the median (FrameSample), so memory
// is at most max_sample x W x H x 3 bytes plus 16 bytes per pixel of sums and counts.
#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace p3d::prior {

enum class Method { mask_mean, median };

// An axis-aligned box in pixel coordinates (x1, y1 exclusive edges, as `pro3d detect2d` and
// DAIR/KITTI labels give them).
struct Box {
    double x0 = 0, y0 = 0, x1 = 0, y1 = 0;
};

// The pixels a box masks: columns floor(x0 - margin) .. ceil(x1 + margin) - 1 and the same for rows,
// clipped to the image. Sets mask bytes to 1 (mask is CV_8U, the frame's size).
void mask_boxes(const std::vector<Box>& boxes, double margin, cv::Mat& mask);

// A bounded sample of a frame stream taken at a stride that doubles whenever the sample is full:
// after t frames it holds frames 0, s, 2s, ... (s the current stride), at most `cap` of them,
// so it covers the whole stream evenly without knowing its length in advance.
class FrameSample {
  public:
    explicit FrameSample(int cap);
    void offer(const cv::Mat& bgr);  // the stream's next frame (copied when kept)
    const std::vector<cv::Mat>& frames() const { return kept_; }
    int stride() const { return stride_; }

  private:
    int cap_, stride_ = 1;
    long seen_ = 0;
    std::vector<cv::Mat> kept_;
};

// Per-pixel, per-channel median of 8-bit images of one size and type: the lower middle value
// (element (n - 1) / 2 of the sorted n values).
cv::Mat temporal_median(const std::vector<cv::Mat>& frames);

struct PriorStats {
    int frames = 0;
    long filled = 0;  // mask-mean: pixels never seen unmasked (filled from the median)
};

// Accumulates frames of one camera (all the same size, 8-bit BGR).
class PriorAccumulator {
  public:
    explicit PriorAccumulator(int max_sample = 50);
    // Adds one frame; `mask` (CV_8U, same size, nonzero = object) may be empty (nothing masked).
    // InputError naming `where` when the size differs from the first frame's.
    void add(const cv::Mat& bgr, const cv::Mat& mask, const std::string& where);
    int frames() const { return stats_.frames; }
    cv::Size size() const { return {W_, H_}; }
    // The prior. mask_mean: rounded mean of the unmasked values, median fill elsewhere.
    cv::Mat build(Method m, PriorStats* stats = nullptr) const;

  private:
    int W_ = 0, H_ = 0;
    std::vector<uint32_t> sum_;    // [H, W, 3] unmasked sums
    std::vector<uint32_t> count_;  // [H, W] unmasked frames
    FrameSample sample_;
    PriorStats stats_;
};

// Frame brightness for the day/night split: mean of the BT.601 luma (cv::COLOR_BGR2GRAY), 0..255.
double mean_luma(const cv::Mat& bgr);

// PSNR in dB of two 8-bit images of one size and type over all channels (+inf when equal).
double psnr(const cv::Mat& a, const cv::Mat& b);

// Writes an image atomically: encoded by the extension of `path`, written to "<path>.tmp" in the
// same folder, then renamed. InputError naming the file on any failure.
void write_image_atomic(const std::string& path, const cv::Mat& img);

}  // namespace p3d::prior
