#pragma once
// The DINO 2D detector over one frame: decoded pixels -> preprocess (pro3d/models/dino/preprocess.h)
// -> network -> post-process -> boxes in original-image pixels, descending score.
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "engine/ctx.h"
#include "engine/pack_options.h"
#include "pro3d/models/dino/config.h"
#include "pro3d/models/dino/dino_model.h"
#include "weights_io/tensor_file.h"

namespace p3d::dino {

struct Detection2D {
    float x0 = 0, y0 = 0, x1 = 0, y1 = 0;
    float score = 0;
    int class_id = 0;
};

class DinoDetector {
  public:
    // Opens a weights file with metadata graph "dino" (InputError otherwise).
    DinoDetector(const std::string& weights_path, WinoWeights wino, bool exact);
    const DinoConfig& config() const { return cfg_; }
    Ctx& ctx() { return ctx_; }
    // bgr: 8-bit 3-channel. Keeps detections with score >= thresh (as float32).
    void run(const cv::Mat& bgr, float thresh, std::vector<Detection2D>& out, const std::string& where);

  private:
    TensorFile file_;
    DinoConfig cfg_;
    DinoModel model_;
    Ctx ctx_;
};

}  // namespace p3d::dino
