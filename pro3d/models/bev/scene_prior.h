#pragma once
// The camera's scene prior beside the frame, for the models whose stem takes one (BEVHeight with
// use_prior, Pro3D; docs/pro3d.md "Scene prior"): the checks (a prior for a model without
// use_prior, none for one with it, a size other than the frame's), the prior's preprocessing
// (the frame's; redone only when its bytes change), the 6-channel network input and the camera
// drift against it. The one copy both frame pipelines (pro3d/models/bev/detector.cpp,
// pro3d/models/pro3d/detector.cpp) run.
#include <string>

#include <opencv2/core.hpp>

#include "engine/ctx.h"
#include "engine/tensor.h"
#include "pro3d/models/bev/preprocess.h"

namespace p3d {

// Camera drift of one frame against its prior (pro3d/models/data/drift.h): score in
// full-resolution pixels (-1: not measured, +inf: alignment failed), response 0..1 (low:
// unreliable), warning when score > kDriftWarnPx with a reliable response.
struct PriorDrift {
    double px = -1, response = 0;
    bool warning = false;
    double ms = 0;
};

class ScenePriorInput {
  public:
    // The preprocessed prior's buffer [1, 3, final_h, final_w] (once, at detector construction).
    void init(int final_h, int final_w);
    // InputError("<where>: ...") for a prior given to a model without use_prior or missing for one
    // with it; InputError("<prior_name>: ...") for a prior whose size is not the frame's.
    static void check(bool use_prior, const cv::Mat& bgr, const cv::Mat* prior, const std::string& where,
                      const std::string& prior_name);
    // The preprocessed prior (null without one). A camera's prior is the same image frame after
    // frame: it goes through `pre` again only when its pixels differ from the last one's (a byte
    // compare, ~1 % of the resize).
    const Tensor* preprocess(const cv::Mat* prior, Preprocessor& pre, const std::string& where);
    // The drift on every interval-th frame with a prior (the first included; 0: never; frames
    // smaller than 64x32 are not measured). OpenCV's phase correlation allocates its buffers.
    void drift(const cv::Mat& bgr, const cv::Mat* prior, int interval, PriorDrift& out);

  private:
    Tensor prep_;        // [1, 3, H, W]
    cv::Mat src_;        // the prior prep_ was preprocessed from (8-bit, source size)
    long frames_ = 0;    // frames run with a prior (the drift interval's counter)
    std::string where_;  // message prefix, built in a reused buffer
};

// The network input: frame [B, 3, H, W] alone (prior null) or with prior [B, 3, H, W] after it
// per sample, [B, 6, H, W] (H, W = final_h, final_w). InputError("<graph>: ...") when the prior's
// presence does not match use_prior.
Tensor frame_with_prior(const Tensor& frame, const Tensor* prior, bool use_prior, int final_h, int final_w, Ctx& ctx,
                        const char* graph);

}  // namespace p3d
