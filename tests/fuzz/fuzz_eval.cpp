// Evaluator inputs (pro3d eval): one frame of ground truth and predictions as KITTI label text
// (split at the first NUL byte), evaluated with KITTI R40 and COCO. Every AP must be a finite
// percentage.
#include <cmath>

#include "engine/check.h"
#include "pro3d/tools/eval/coco_eval.h"
#include "pro3d/tools/eval/kitti_eval.h"
#include "tests/fuzz/fuzz_util.h"

using namespace p3d;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const auto [gt, dt] = fuzz::split2(data, size);
    try {
        eval::EvalFrame f;
        f.id = "000000";
        f.gt = parse_kitti_label(gt, "gt/000000.txt");
        f.dt = parse_kitti_label(dt, "pred/000000.txt");
        if (f.gt.size() > 64 || f.dt.size() > 64) return 0;  // keep one run fast; sizes are not the target
        eval::KittiResult r = eval::kitti_eval({f});
        for (size_t c = 0; c < r.classes.size(); ++c)
            for (int m = 0; m < 3; ++m)
                for (int s = 0; s < 2; ++s)
                    for (int d = 0; d < 3; ++d) {
                        const eval::Curve& cv = r.at(c, (eval::Metric)m, (eval::Set)s, d);
                        fuzz::check(std::isfinite(cv.ap) && cv.ap >= 0 && cv.ap <= 100 + 1e-9, "KITTI AP in [0, 100]");
                    }
        eval::CocoResult co = eval::coco_eval({f});
        for (const eval::CocoClass& k : co.classes)
            fuzz::check(k.n_gt == 0 || (std::isfinite(k.map) && k.map >= 0 && k.map <= 100 + 1e-9), "COCO mAP in [0, 100]");
    } catch (const InputError&) {
    }
    return 0;
}
