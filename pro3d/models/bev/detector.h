#pragma once
// The whole BEVHeight frame pipeline for one fixed (or changing) roadside camera:
//   image -> preprocess -> network (pro3d/models/bev/model.h) -> decode + circle NMS -> KITTI/JSON export.
// The frustum plan and the camera vector are rebuilt only when the calibration changes.
// Weights file metadata: "config" (BevHeightConfig, required), "preprocess" (PreprocessConfig,
// optional; final_dim always comes from the model config), "label_export" (LabelExportConfig, optional).
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "engine/ctx.h"
#include "engine/pack_options.h"
#include "pro3d/models/bev/decode.h"
#include "pro3d/models/bev/export_labels.h"
#include "pro3d/models/bev/model.h"
#include "pro3d/models/bev/plan_cache.h"
#include "pro3d/models/bev/preprocess.h"
#include "pro3d/models/bev/scene_prior.h"
#include "pro3d/models/bev/voxel_pool.h"
#include "weights_io/tensor_file.h"

namespace p3d {

struct BevFrameResult {
    std::vector<Box3D> boxes;          // every decoded box (ego frame, bottom centre)
    std::vector<ExportedBox> exported;  // after the score cut + class map
    PriorDrift drift;                   // use_prior: camera drift against the prior (scene_prior.h)
    double ms_preprocess = 0, ms_network = 0, ms_decode = 0, ms_plan = 0;
    bool plan_rebuilt = false;
};

// What a BEVHeight model loaded from one file holds: immutable after load, so detector instances
// on separate threads share one copy (forward() is const; Tensor counts are atomic).
struct BevWeights {
    TensorFile file;
    BevHeightModel model;
    PreprocessConfig pre;
    DecodeConfig decode;
    LabelExportConfig label_export;
    bool exact = false;
    // Opens and loads the weights (InputError on a bad file). `fmt` picks the default KITTI class
    // map (DAIR or Rope3D) unless the file carries "label_export".
    static std::shared_ptr<const BevWeights> load(const std::string& weights_path, CalibFormat fmt, bool exact,
                                                  WinoWeights wino = WinoWeights::per_call,
                                                  Precision prec = Precision::fp32);
};

// One instance: the shared weights plus its own activation pool, plan, preprocessing and decode
// scratch (one thread at a time). A use_prior model takes the camera's scene prior exactly as
// Pro3DDetector does (the same ScenePriorInput: checks, preprocessing only when the prior's
// bytes change, drift on every drift_interval-th frame).
class BevDetector {
  public:
    BevDetector(const std::string& weights_path, CalibFormat fmt, bool exact,
                WinoWeights wino = WinoWeights::per_call);
    explicit BevDetector(std::shared_ptr<const BevWeights> w);
    const PreprocessConfig& preprocess_config() const { return pre_.config(); }
    const BevHeightConfig& model_config() const { return w_->model.config(); }
    Ctx& ctx() { return ctx_; }
    const LabelExportConfig& export_config() const { return w_->label_export; }
    // As Pro3DDetector::drift_interval (0: never measure; OpenCV allocates when it measures).
    int drift_interval = 1;
    // bgr: 8-bit image of the configured source size; cam: its calibration; prior_bgr: the
    // camera's scene prior (same size as bgr) for a use_prior model, else null (InputError
    // naming `where` / `prior_name` on a mismatch).
    void run(const cv::Mat& bgr, const cv::Mat* prior_bgr, const CameraModel& cam, BevFrameResult& out,
             const std::string& where, const std::string& prior_name = "scene prior");
    void run(const cv::Mat& bgr, const CameraModel& cam, BevFrameResult& out, const std::string& where) {
        run(bgr, nullptr, cam, out, where);
    }

  private:
    std::shared_ptr<const BevWeights> w_;
    Preprocessor pre_;
    BoxDecoder decoder_;
    Ctx ctx_;
    Tensor img_;  // [1, 3, H, W]
    ScenePriorInput prior_;
    PlanCache plan_;
    BevHeadOutputs heads_;
};

}  // namespace p3d
