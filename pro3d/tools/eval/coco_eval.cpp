// COCO 2D mAP following pycocotools' evaluateImg/accumulate: per frame, detections sorted by
// score (stable), each takes the unmatched GT of highest IoU >= t; pooled detections sorted by
// score (stable), precision made monotone, sampled at recall 0, 0.01, ..., 1 (searchsorted left).
#include "pro3d/tools/eval/coco_eval.h"

#include <algorithm>
#include <numeric>

#include "pro3d/tools/eval/iou.h"

namespace p3d::eval {

double coco_ap(const std::vector<double>& scores, const std::vector<char>& tp, int n_gt) {
    if (n_gt <= 0) return -1;
    std::vector<size_t> order(scores.size());
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return scores[a] > scores[b]; });
    size_t n = order.size();
    std::vector<double> rc(n), pr(n);
    double ctp = 0, cfp = 0;
    for (size_t k = 0; k < n; ++k) {
        if (tp[order[k]])
            ctp++;
        else
            cfp++;
        rc[k] = ctp / n_gt;
        pr[k] = ctp / (ctp + cfp);
    }
    for (size_t k = n; k-- > 1;) pr[k - 1] = std::max(pr[k - 1], pr[k]);
    double sum = 0;
    for (int r = 0; r <= 100; ++r) {
        double thr = r / 100.0;
        auto it = std::lower_bound(rc.begin(), rc.end(), thr);
        if (it != rc.end()) sum += pr[it - rc.begin()];
    }
    return 100.0 * sum / 101.0;
}

CocoResult coco_eval(const std::vector<EvalFrame>& frames, const std::vector<std::string>& classes) {
    CocoResult res;
    double msum = 0;
    int mcount = 0;
    for (const std::string& cls : classes) {
        CocoClass cc;
        cc.cls = cls;
        for (int ti = 0; ti < 10; ++ti) {
            double t = 0.5 + 0.05 * ti;
            std::vector<double> scores;
            std::vector<char> tps;
            int n_gt = 0;
            for (const EvalFrame& f : frames) {
                std::vector<size_t> g, d;
                for (size_t i = 0; i < f.gt.size(); ++i)
                    if (merged_class(f.gt[i].type) == cls) g.push_back(i);
                for (size_t j = 0; j < f.dt.size(); ++j)
                    if (merged_class(f.dt[j].type) == cls) d.push_back(j);
                std::stable_sort(d.begin(), d.end(),
                                 [&](size_t a, size_t b) { return f.dt[a].score > f.dt[b].score; });
                if (d.size() > 100) d.resize(100);
                n_gt += (int)g.size();
                std::vector<char> gm(g.size(), 0);
                for (size_t j : d) {
                    double best = std::min(t, 1 - 1e-10);
                    long m = -1;
                    for (size_t gi = 0; gi < g.size(); ++gi) {
                        if (gm[gi]) continue;
                        double iou = iou_2d(f.dt[j].box2d, f.gt[g[gi]].box2d);
                        if (iou < best) continue;
                        best = iou;
                        m = (long)gi;
                    }
                    if (m >= 0) gm[m] = 1;
                    scores.push_back(f.dt[j].score);
                    tps.push_back(m >= 0);
                }
            }
            cc.n_gt = n_gt;
            cc.ap[ti] = coco_ap(scores, tps, n_gt);
        }
        if (cc.n_gt > 0) {
            double s = 0;
            for (double a : cc.ap) s += a;
            cc.map = s / 10;
            cc.ap50 = cc.ap[0];
            cc.ap75 = cc.ap[5];
            msum += cc.map;
            mcount++;
        }
        res.classes.push_back(cc);
    }
    res.map = mcount ? msum / mcount : -1;
    return res;
}

}  // namespace p3d::eval
