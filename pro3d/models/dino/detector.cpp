#include "pro3d/models/dino/detector.h"

#include "engine/check.h"
#include "pro3d/models/dino/preprocess.h"
#include "weights_io/weight_store.h"

namespace p3d::dino {

std::shared_ptr<const DinoWeights> DinoWeights::load(const std::string& path, WinoWeights wino, bool exact, Precision prec) {
    auto w = std::make_shared<DinoWeights>();
    w->file = TensorFile::open(path);
    if (w->file.meta("graph") != "dino")
        throw_input(path, ": metadata graph is '", w->file.meta("graph"), "', expected 'dino' (export.py --dino)");
    w->exact = exact;
    WeightStore ws(w->file);
    ws.wino_weights = wino;
    ws.precision = prec;
    w->cfg = DinoConfig::from_json(ws.config(), path);
    w->model.load(ws, w->cfg);
    ws.check_all_used();
    w->file.unmap();  // every weight is copied: the file may change from here on
    return w;
}

DinoDetector::DinoDetector(const std::string& path, WinoWeights wino, bool exact)
    : DinoDetector(DinoWeights::load(path, wino, exact)) {}

DinoDetector::DinoDetector(std::shared_ptr<const DinoWeights> w) : w_(std::move(w)) { ctx_.exact = w_->exact; }

void DinoDetector::run(const cv::Mat& bgr, float thresh, std::vector<Detection2D>& out, const std::string& where) {
    run(bgr, thresh, out, where, ctx_);
}

void DinoDetector::run(const cv::Mat& bgr, float thresh, std::vector<Detection2D>& out, const std::string& where,
                       Ctx& ctx) {
    DinoImage img = pre_.run(bgr, w_->cfg, ctx, where);
    DinoOutput o = w_->model.forward(img.x, ctx);
    Tensor dets = w_->model.post_process(o, (float)img.orig_h, (float)img.orig_w, ctx);
    out.clear();
    for (int64_t r = 0; r < dets.dim(0); ++r) {
        const float* d = dets.data() + r * 6;
        if (d[4] < thresh) continue;
        out.push_back({d[0], d[1], d[2], d[3], d[4], (int)d[5]});
    }
}

}  // namespace p3d::dino
