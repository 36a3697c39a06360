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

BevDetector::BevDetector(const std::string& path, CalibFormat fmt, bool exact, WinoWeights wino)
    : file_(TensorFile::open(path)), pre_(PreprocessConfig{}), decoder_(DecodeConfig{}) {
    ctx_.exact = exact;
    {
        WeightStore ws(file_);
        ws.wino_weights = wino;
        model_.load(ws);
    }
    const BevHeightConfig& mc = model_.config();
    PreprocessConfig pc = preprocess_of(file_);
    pc.final_h = mc.final_h;
    pc.final_w = mc.final_w;
    pc.validate(path);
    pre_ = Preprocessor(pc);
    DecodeConfig dc = mc.decode();
    decoder_ = BoxDecoder(dc);
    nlohmann::json ej = meta_json(file_, "label_export");
    export_ = fmt == CalibFormat::rope3d ? LabelExportConfig::rope3d() : LabelExportConfig::dair();
    if (!ej.empty()) export_ = LabelExportConfig::from_json(ej, path + " (metadata 'label_export')");
    img_ = Tensor::empty({1, 3, pc.final_h, pc.final_w});
    file_.unmap();  // every weight is copied: the file may change from here on
}

void BevDetector::run(const cv::Mat& bgr, const CameraModel& cam, BevFrameResult& out, const std::string& where) {
    auto t0 = std::chrono::steady_clock::now();
    out.plan_rebuilt = false;
    // A fixed roadside camera: the plan depends only on the calibration (and the fixed ida/bda).
    out.plan_rebuilt = plan_.update(cam, pre_.aug(), model_.config().grid());
    out.ms_plan = ms_since(t0);
    t0 = std::chrono::steady_clock::now();
    pre_.run(bgr, img_.data(), where);
    out.ms_preprocess = ms_since(t0);
    t0 = std::chrono::steady_clock::now();
    model_.forward(img_, plan_.cam_vec, plan_.plan, ctx_, heads_);
    out.ms_network = ms_since(t0);
    t0 = std::chrono::steady_clock::now();
    decoder_.decode(heads_.tasks, 0, out.boxes);
    out.exported = export_boxes(out.boxes, decoder_.config().class_names, cam, export_);
    out.ms_decode = ms_since(t0);
}

}  // namespace p3d
