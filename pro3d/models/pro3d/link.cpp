#include "pro3d/models/pro3d/link.h"

#include <algorithm>
#include <numeric>

#include "engine/check.h"
#include "pro3d/models/bev/export_labels.h"

namespace p3d {

double iou_xyxy(const double a[4], const double b[4]) {
    const double iw = std::max(0.0, std::min(a[2], b[2]) - std::max(a[0], b[0]));
    const double ih = std::max(0.0, std::min(a[3], b[3]) - std::max(a[1], b[1]));
    const double inter = iw * ih;
    const double uni = std::max(0.0, a[2] - a[0]) * std::max(0.0, a[3] - a[1]) +
                       std::max(0.0, b[2] - b[0]) * std::max(0.0, b[3] - b[1]) - inter;
    return uni > 0 ? inter / uni : 0.0;
}

void link_prompts(const std::vector<Box3D>& boxes, const float* pb, const int* grp, int kp, const Mat3& K,
                  const Mat4& T, int img_w, int img_h, double thr, const int* box_prompt, PromptLink& out) {
    P3D_CHECK(kp >= 0 && img_w > 0 && img_h > 0, "link: ", kp, " prompts, image ", img_w, "x", img_h);
    const int m = (int)boxes.size();
    out.proj.resize(m);
    out.iou.assign((size_t)m * kp, 0.0);
    out.assign.assign(m, -1);
    out.iou_2d.assign(m, 0.0);
    out.unlifted.assign(kp, 1);
    for (int i = 0; i < m; ++i) {
        box_image_rect(boxes[i], K, T, img_w, img_h, out.proj[i].data());
        for (int k = 0; k < kp; ++k) {
            const double p[4] = {pb[4 * k], pb[4 * k + 1], pb[4 * k + 2], pb[4 * k + 3]};
            out.iou[(size_t)i * kp + k] = iou_xyxy(out.proj[i].data(), p);
        }
    }
    if (box_prompt) {
        for (int i = 0; i < m; ++i) {
            const int k = box_prompt[i];
            P3D_CHECK(k >= 0 && k < kp, "link: box ", i, " belongs to prompt ", k, " of ", kp);
            out.iou_2d[i] = out.iou[(size_t)i * kp + k];
            out.assign[i] = out.iou_2d[i] >= thr ? k : -1;
            out.unlifted[k] = 0;
        }
        return;
    }
    std::vector<int>& order = out.order;
    order.resize(m);
    std::iota(order.begin(), order.end(), 0);
    // descending score, ties by index: stable_sort's order without its temporary buffer (a heap
    // allocation per frame)
    std::sort(order.begin(), order.end(), [&](int a, int b) {
        return boxes[a].score > boxes[b].score || (boxes[a].score == boxes[b].score && a < b);
    });
    for (int i : order) {
        double best = 0.0, cand_iou = -1.0;
        int cand = -1;
        for (int k = 0; k < kp; ++k) {
            if (grp[k] != boxes[i].label) continue;
            const double v = out.iou[(size_t)i * kp + k];
            best = std::max(best, v);
            if (out.unlifted[k] && v >= thr && v > cand_iou) cand = k, cand_iou = v;
        }
        out.iou_2d[i] = best;
        if (cand >= 0) {
            out.assign[i] = cand;
            out.iou_2d[i] = cand_iou;
            out.unlifted[cand] = 0;
        }
    }
}

}  // namespace p3d
