#pragma once
// The DINO 2D detector over one frame: decoded pixels -> preprocess (pro3d/models/dino/preprocess.h)
// -> network -> post-process -> boxes in original-image pixels, descending score.
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "engine/ctx.h"
#include "engine/pack_options.h"
#include "pro3d/models/dino/config.h"
#include "pro3d/models/dino/dino_model.h"
#include "pro3d/models/dino/preprocess.h"
#include "weights_io/tensor_file.h"

namespace p3d::dino {

struct Detection2D {
    float x0 = 0, y0 = 0, x1 = 0, y1 = 0;
    float score = 0;
    int class_id = 0;
};

// A loaded DINO model: immutable after load, shared by detector instances on separate threads.
struct DinoWeights {
    TensorFile file;
    DinoConfig cfg;
    DinoModel model;
    bool exact = false;
    // Opens a weights file with metadata graph "dino" (InputError otherwise).
    static std::shared_ptr<const DinoWeights> load(const std::string& weights_path, WinoWeights wino, bool exact,
                                                   Precision prec = Precision::fp32);
};

// One instance: the shared weights plus its own activation pool (one thread at a time).
class DinoDetector {
  public:
    DinoDetector(const std::string& weights_path, WinoWeights wino, bool exact);
    explicit DinoDetector(std::shared_ptr<const DinoWeights> w);
    const DinoConfig& config() const { return w_->cfg; }
    Ctx& ctx() { return ctx_; }
    // bgr: 8-bit 3-channel. Keeps detections with score >= thresh (as float32).
    void run(const cv::Mat& bgr, float thresh, std::vector<Detection2D>& out, const std::string& where);
    // The same with activations from `ctx` instead of this instance's pool: a caller that runs
    // DINO before its own network (Pro3DDetector) keeps one pool for both stages, so the frame's
    // peak is the larger stage's, not the sum (nothing of the 2D stage is alive when it returns).
    void run(const cv::Mat& bgr, float thresh, std::vector<Detection2D>& out, const std::string& where, Ctx& ctx);

  private:
    std::shared_ptr<const DinoWeights> w_;
    Ctx ctx_;
    DinoPreprocessor pre_;
};

}  // namespace p3d::dino
