#pragma once
// Inputs of `pro3d prior`: frames from a folder of images or a video file, and per-frame 2D boxes
// from box files.
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/videoio.hpp>

#include "pro3d/tools/prior/prior.h"

namespace p3d::prior {

// Image files of a folder (extensions .jpg .jpeg .png .bmp .tif .tiff .webp, any case), sorted by
// name. InputError naming the folder when it is missing or holds no image.
std::vector<std::string> list_frames(const std::string& dir);

// One stream of frames: a folder (decoded in parallel in batches) or a video (decoded in order).
// Frame names are the file paths; stems are the file names without extension (video: the frame
// index as %06d). InputError naming the file on anything unreadable.
class FrameSource {
  public:
    static FrameSource folder(const std::string& dir, int max_frames);
    static FrameSource video(const std::string& path, int max_frames);
    // Decodes up to n next frames into out (cleared first); false when the stream has ended.
    bool next_batch(int n, std::vector<cv::Mat>& out, std::vector<std::string>& names, std::vector<std::string>& stems);
    long total() const { return total_; }  // frame count, or -1 when a video does not say

  private:
    std::vector<std::string> files_;
    size_t pos_ = 0;
    std::shared_ptr<cv::VideoCapture> cap_;
    std::string video_path_;
    long total_ = -1, max_frames_ = -1, read_ = 0;
};

// Box file of frame `stem` in `dir`: <stem>.json, either the object `pro3d detect2d` writes
// ({"detections": [{"box": [x0, y0, x1, y1], "score": s, ...}]}; detections with score < min_score
// are dropped) or a DAIR-V2X label list (objects with "2d_box"), else <stem>.txt, a KITTI label file
// (bbox = fields 5-8). InputError naming the file when neither exists or the file is malformed.
std::vector<Box> read_boxes(const std::string& dir, const std::string& stem, double min_score);

}  // namespace p3d::prior
