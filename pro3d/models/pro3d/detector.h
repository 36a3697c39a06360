#pragma once
// The whole Pro3D frame for one fixed roadside camera (docs/pro3d.md):
//   frame (+ scene prior) -> BEVHeight preprocessing (the same for both) -> 6-channel input;
//   prompts: external 2D boxes, or the bundled 2D detector's (pro3d/models/dino/detector.h)
//   -> mapped through the frame's ida into network-input pixels -> Pro3DModel (joint or
//   per-prompt) -> decode + NMS -> KITTI/JSON export -> the 2D <-> 3D link.
// The frustum plan and the camera vector are rebuilt only when the calibration changes.
// Weights metadata as BevDetector's ("config" = Pro3DConfig, "preprocess", "label_export").
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "engine/ctx.h"
#include "engine/pack_options.h"
#include "pro3d/models/bev/decode.h"
#include "pro3d/models/bev/export_labels.h"
#include "pro3d/models/bev/plan_cache.h"
#include "pro3d/models/bev/preprocess.h"
#include "pro3d/models/bev/scene_prior.h"
#include "pro3d/models/bev/voxel_pool.h"
#include "pro3d/models/dino/detector.h"
#include "pro3d/models/pro3d/link.h"
#include "pro3d/models/pro3d/model.h"
#include "pro3d/models/pro3d/prompts.h"
#include "weights_io/tensor_file.h"

namespace p3d {

struct Pro3DFrameResult {
    std::vector<Prompt2D> prompts;      // the prompts of this frame (clipped, original pixels)
    std::vector<Box3D> boxes;           // decoded 3D boxes (before the export's score cut)
    std::vector<ExportedBox> exported;  // after the score cut + class map
    std::vector<int> prompt_of;         // [exported] the prompt it came from / was linked to, -1 none
    std::vector<double> iou_2d;         // [exported] IoU of its projection with that prompt
    std::vector<uint8_t> unsupported;   // [exported] 1 = its projection matches no prompt
    std::vector<int> unlifted;          // prompts with no exported box
    PriorDrift drift;                   // camera drift against the prior, measured when one is given
    double ms_preprocess = 0, ms_detect2d = 0, ms_network = 0, ms_decode = 0;
};

// The DAIR (or Rope3D) KITTI map plus Pro3D's group and prompt class names (vehicle -> Car;
// cyclist, tricyclist, motorcyclist, barrowlist -> Cyclist).
LabelExportConfig pro3d_label_export(CalibFormat fmt);

// A loaded Pro3D model (and its optional 2D detector): immutable after load, so detector
// instances on separate threads share one copy.
struct Pro3DWeights {
    TensorFile file;
    Pro3DModel model;
    PreprocessConfig pre;
    DecodeConfig decode;
    LabelExportConfig label_export;
    std::shared_ptr<const dino::DinoWeights> dino;  // null: prompts must be given
    std::vector<int> dino_to_prompt;    // DINO class -> prompt class, -1 = not a prompt class
    std::vector<int> group_label;       // prompt class -> head label of its group
    bool exact = false;
    // weights: graph "pro3d". detector2d: optional DINO weights for the frame's own prompts.
    static std::shared_ptr<const Pro3DWeights> load(const std::string& weights_path, CalibFormat fmt, bool exact,
                                                    WinoWeights wino, const std::string& detector2d_path,
                                                    Precision prec = Precision::fp32);
};

// One instance: the shared weights plus its own activation pool, plan, preprocessing, decode and
// link scratch (one thread at a time). After the first frame with a given prompt count, run()
// makes no heap allocation except for the drift score with a scene prior (OpenCV's phase
// correlation allocates its buffers).
class Pro3DDetector {
  public:
    Pro3DDetector(const std::string& weights_path, CalibFormat fmt, bool exact, WinoWeights wino,
                  const std::string& detector2d_path);
    explicit Pro3DDetector(std::shared_ptr<const Pro3DWeights> w);
    const Pro3DConfig& config() const { return w_->model.config(); }
    const PreprocessConfig& preprocess_config() const { return pre_.config(); }
    bool has_detector2d() const { return dino_.has_value(); }
    Ctx& ctx() { return ctx_; }
    float score_threshold_2d = 0.3f;    // the 2D detector's boxes kept as prompts (paper's cut)
    // Camera drift against the scene prior is measured on every drift_interval-th frame with a
    // prior (the first included); 0: never. OpenCV's phase correlation allocates its buffers, so
    // only frames without the measurement are allocation-free.
    int drift_interval = 1;
    // bgr / prior_bgr: 8-bit, source size; prompts: external (original-image pixels; validated
    // and clipped here) or null for the bundled 2D detector's.
    void run(const cv::Mat& bgr, const cv::Mat* prior_bgr, const CameraModel& cam,
             const std::vector<Prompt2D>* prompts, Pro3DFrameResult& out, const std::string& where,
             const std::string& prior_name = "scene prior");

  private:
    std::shared_ptr<const Pro3DWeights> w_;
    Preprocessor pre_;
    BoxDecoder decoder_;
    std::optional<dino::DinoDetector> dino_;
    Ctx ctx_;
    Tensor img_;                        // preprocessed [1, 3, H, W]
    ScenePriorInput prior_;             // the prior's checks, preprocessing and drift (shared with BEVHeight)
    PlanCache plan_;
    BevHeadOutputs heads_;
    std::vector<dino::Detection2D> dets_;
    std::vector<float> boxes_net_, orig_;
    std::vector<int> classes_, groups_, box_prompt_;
    std::vector<Pro3DPromptBox> kept_;
    Pro3DPass pass_;                    // per_prompt: one pass's heads and boxes (reused)
    std::vector<Box3D> one_;
    std::vector<ExportedBox> one_exp_;
    PromptLink link_;
    std::string where_;                 // message prefixes, built in reused buffers
};

}  // namespace p3d
