#include "pro3d/models/bev/scene_prior.h"

#include <chrono>
#include <cstring>

#include "engine/check.h"
#include "pro3d/models/bev/frame_util.h"
#include "pro3d/models/data/drift.h"

namespace p3d {

namespace {

bool same_pixels(const cv::Mat& a, const cv::Mat& b) {
    if (a.empty() || a.size() != b.size() || a.type() != b.type()) return false;
    const size_t row = (size_t)a.cols * a.elemSize();
    for (int y = 0; y < a.rows; ++y)
        if (std::memcmp(a.ptr(y), b.ptr(y), row) != 0) return false;
    return true;
}

}  // namespace

void ScenePriorInput::init(int final_h, int final_w) { prep_ = Tensor::empty({1, 3, final_h, final_w}); }

void ScenePriorInput::check(bool use_prior, const cv::Mat& bgr, const cv::Mat* prior, const std::string& where,
                            const std::string& prior_name) {
    if (use_prior && !prior)
        throw_input(where, ": this model was trained with a scene prior; pass the camera's prior image (--prior)");
    if (!use_prior && prior) throw_input(where, ": this model takes no scene prior");
    if (prior && (prior->cols != bgr.cols || prior->rows != bgr.rows))
        throw_input(prior_name, ": scene prior is ", prior->cols, "x", prior->rows, ", the frame (", where, ") ", bgr.cols,
                    "x", bgr.rows);
}

const Tensor* ScenePriorInput::preprocess(const cv::Mat* prior, Preprocessor& pre, const std::string& where) {
    if (!prior) return nullptr;
    if (!same_pixels(*prior, src_)) {
        pre.run(*prior, prep_.data(), where_.assign(where).append(" (scene prior)"));
        prior->copyTo(src_);  // reuses the buffer while the size stays
    }
    return &prep_;
}

void ScenePriorInput::drift(const cv::Mat& bgr, const cv::Mat* prior, int interval, PriorDrift& out) {
    // A bumped camera invalidates both the prior and the calibration: score every frame.
    out = PriorDrift{};
    const bool drift_frame = interval > 0 && frames_ % interval == 0;
    if (prior) ++frames_;
    if (prior && drift_frame && bgr.cols >= 64 && bgr.rows >= 32) {
        const auto t0 = std::chrono::steady_clock::now();
        DriftEstimate est;
        out.px = drift_score(bgr, *prior, &est);
        out.response = est.response;
        out.warning = est.ok && est.response >= 0.2 && out.px > kDriftWarnPx;
        out.ms = ms_since(t0);
    }
}

Tensor frame_with_prior(const Tensor& frame, const Tensor* prior, bool use_prior, int final_h, int final_w, Ctx& ctx,
                        const char* graph) {
    if (use_prior && !prior) throw_input(graph, ": the model uses a scene prior (use_prior) and the frame has none");
    if (!use_prior && prior) throw_input(graph, ": a prior was given to a model without use_prior");
    P3D_CHECK(frame.ndim() == 4 && frame.dim(1) == 3 && frame.dim(2) == final_h && frame.dim(3) == final_w, graph,
              " expects a frame [B, 3, ", final_h, ", ", final_w, "], got ", frame.shape().to_string());
    if (!prior) return frame;
    P3D_CHECK(prior->shape() == frame.shape(), graph, " expects a prior ", frame.shape().to_string(), ", got ",
              prior->shape().to_string());
    const int64_t n = frame.dim(0), per = frame.numel() / n;
    Tensor x = ctx.arena.alloc({n, 6, final_h, final_w});
    for (int64_t b = 0; b < n; ++b) {
        std::memcpy(x.data() + 2 * b * per, frame.data() + b * per, sizeof(float) * per);
        std::memcpy(x.data() + (2 * b + 1) * per, prior->data() + b * per, sizeof(float) * per);
    }
    return x;
}

}  // namespace p3d
