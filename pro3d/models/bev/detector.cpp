#include "pro3d/models/bev/detector.h"

#include <chrono>

#include "engine/check.h"
#include "pro3d/models/bev/frame_util.h"
#include "weights_io/weight_store.h"

namespace p3d {

namespace {

PreprocessConfig preprocess_of(const TensorFile& f) {
    nlohmann::json j = meta_json(f, "preprocess");
    PreprocessConfig c = PreprocessConfig::from_json(j, f.path() + " (metadata 'preprocess')");
    return c;
}

}  // namespace

std::shared_ptr<const BevWeights> BevWeights::load(const std::string& path, CalibFormat fmt, bool exact,
                                                   WinoWeights wino, Precision prec) {
    auto w = std::make_shared<BevWeights>();
    w->file = TensorFile::open(path);
    w->exact = exact;
    {
        WeightStore ws(w->file);
        ws.wino_weights = wino;
        ws.precision = prec;
        w->model.load(ws);
    }
    const BevHeightConfig& mc = w->model.config();
    PreprocessConfig pc = preprocess_of(w->file);
    pc.final_h = mc.final_h;
    pc.final_w = mc.final_w;
    pc.validate(path);
    w->pre = pc;
    w->decode = mc.decode();
    nlohmann::json ej = meta_json(w->file, "label_export");
    w->label_export = fmt == CalibFormat::rope3d ? LabelExportConfig::rope3d() : LabelExportConfig::dair();
    if (!ej.empty())
        w->label_export = LabelExportConfig::from_json(ej, path + " (metadata 'label_export')", w->label_export);
    w->file.unmap();  // every weight is copied: the file may change from here on
    return w;
}

BevDetector::BevDetector(const std::string& path, CalibFormat fmt, bool exact, WinoWeights wino)
    : BevDetector(BevWeights::load(path, fmt, exact, wino)) {}

BevDetector::BevDetector(std::shared_ptr<const BevWeights> w)
    : w_(std::move(w)), pre_(w_->pre), decoder_(w_->decode) {
    ctx_.exact = w_->exact;
    img_ = Tensor::empty({1, 3, w_->pre.final_h, w_->pre.final_w});
    if (w_->model.config().use_prior) prior_.init(w_->pre.final_h, w_->pre.final_w);
}

void BevDetector::run(const cv::Mat& bgr, const cv::Mat* prior, const CameraModel& cam, BevFrameResult& out,
                      const std::string& where, const std::string& prior_name) {
    const BevHeightConfig& cfg = w_->model.config();
    ScenePriorInput::check(cfg.use_prior, bgr, prior, where, prior_name);
    auto t0 = std::chrono::steady_clock::now();
    // A fixed roadside camera: the plan depends only on the calibration (and the fixed ida/bda).
    out.plan_rebuilt = plan_.update(cam, pre_.aug(), cfg.grid());
    out.ms_plan = ms_since(t0);
    t0 = std::chrono::steady_clock::now();
    pre_.run(bgr, img_.data(), where);
    const Tensor* prior_t = prior_.preprocess(prior, pre_, where);
    out.ms_preprocess = ms_since(t0);
    prior_.drift(bgr, prior, drift_interval, out.drift);
    t0 = std::chrono::steady_clock::now();
    Tensor img = w_->model.image_input(img_, prior_t, ctx_);
    w_->model.forward(img, plan_.cam_vec, plan_.plan, ctx_, heads_);
    out.ms_network = ms_since(t0);
    t0 = std::chrono::steady_clock::now();
    decoder_.decode(heads_.tasks, 0, out.boxes);
    export_boxes(out.boxes, decoder_.config().class_names, cam, w_->label_export, out.exported);
    out.ms_decode = ms_since(t0);
}

}  // namespace p3d
