#include "pro3d/models/dino/detector.h"

#include "engine/check.h"
#include "pro3d/models/dino/preprocess.h"
#include "weights_io/weight_store.h"

namespace p3d::dino {

DinoDetector::DinoDetector(const std::string& path, WinoWeights wino, bool exact) : file_(TensorFile::open(path)) {
    if (file_.meta("graph") != "dino")
        throw_input(path, ": metadata graph is '", file_.meta("graph"), "', expected 'dino' (export.py --dino)");
    ctx_.exact = exact;
    WeightStore ws(file_);
    ws.wino_weights = wino;
    cfg_ = DinoConfig::from_json(ws.config(), path);
    model_.load(ws, cfg_);
    ws.check_all_used();
    file_.unmap();  // every weight is copied: the file may change from here on
}

void DinoDetector::run(const cv::Mat& bgr, float thresh, std::vector<Detection2D>& out, const std::string& where) {
    DinoImage img = preprocess_dino(bgr, cfg_, ctx_, where);
    DinoOutput o = model_.forward(img.x, ctx_);
    Tensor dets = model_.post_process(o, (float)img.orig_h, (float)img.orig_w, ctx_);
    out.clear();
    for (int64_t r = 0; r < dets.dim(0); ++r) {
        const float* d = dets.data() + r * 6;
        if (d[4] < thresh) continue;
        out.push_back({d[0], d[1], d[2], d[3], d[4], (int)d[5]});
    }
}

}  // namespace p3d::dino
