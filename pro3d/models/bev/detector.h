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
#include "pro3d/models/bev/voxel_pool.h"
#include "weights_io/tensor_file.h"

namespace p3d {

struct BevFrameResult {
    std::vector<Box3D> boxes;          // every decoded box (ego frame, bottom centre)
    std::vector<ExportedBox> exported;  // after the score cut + class map
    double ms_preprocess = 0, ms_network = 0, ms_decode = 0, ms_plan = 0;
    bool plan_rebuilt = false;
};

class BevDetector {
  public:
    // Opens and loads the weights (InputError on a bad file). `fmt` picks the default KITTI class
    // map (DAIR or Rope3D) unless the file carries "label_export".
    BevDetector(const std::string& weights_path, CalibFormat fmt, bool exact,
                WinoWeights wino = WinoWeights::per_call);
    const PreprocessConfig& preprocess_config() const { return pre_.config(); }
    const BevHeightConfig& model_config() const { return model_.config(); }
    Ctx& ctx() { return ctx_; }
    const LabelExportConfig& export_config() const { return export_; }
    // bgr: 8-bit image of the configured source size; cam: its calibration.
    void run(const cv::Mat& bgr, const CameraModel& cam, BevFrameResult& out, const std::string& where);

  private:
    TensorFile file_;
    BevHeightModel model_;
    Preprocessor pre_;
    BoxDecoder decoder_;
    LabelExportConfig export_;
    Ctx ctx_;
    Tensor img_;  // [1, 3, H, W]
    PlanCache plan_;
    BevHeadOutputs heads_;
};

}  // namespace p3d
