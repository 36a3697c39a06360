#pragma once
// The 2D <-> 3D link of Pro3D's output (docs/pro3d.md "2D <-> 3D link" and "Points the
// reference fixes"; reference/p3d_ref/pro3d_model.py link_boxes). Each decoded 3D box is
// projected to its image rectangle (pro3d/models/bev/export_labels.h box_image_rect: 8 corners,
// [K | 0] T_l2c, clipped to the original image), its IoU with every prompt (original-image
// pixels, continuous coordinates, 0 for an empty union) computed, and:
//  * joint (box_prompt null): boxes in descending score order (ties: lower index) each take the
//    unassigned prompt of their group with the highest IoU >= link_iou (ties: lower prompt
//    index); a box without one is unsupported (assign -1) and reports its best IoU over the
//    prompts of its group (0 if none);
//  * per_prompt (box_prompt[i] = the prompt of box i): iou_2d = IoU with its own prompt,
//    unsupported when below link_iou (its prompt still counts as lifted).
// A prompt no box is assigned to (joint) / no box came from (per_prompt) is unlifted.
#include <array>
#include <cstdint>
#include <vector>

#include "pro3d/models/bev/decode.h"
#include "pro3d/models/data/camera.h"

namespace p3d {

struct PromptLink {
    std::vector<std::array<double, 4>> proj;  // [M] projected, clipped boxes (x1, y1, x2, y2)
    std::vector<double> iou;                  // [M * K] row-major, with every prompt
    std::vector<int> assign;                  // [M] prompt index, -1 = unsupported
    std::vector<double> iou_2d;               // [M]
    std::vector<uint8_t> unlifted;            // [K] 1 = no box
    std::vector<int> order;                   // scratch: boxes in greedy order (reused)
};

// boxes: decoded (z bottom, global labels); prompt_boxes [K, 4] xyxy original-image pixels;
// prompt_group[k] = the head label of prompt k's group (Pro3DConfig::group_labels()[class]);
// K_cam / T_l2c / img_w / img_h: the original image's camera.
void link_prompts(const std::vector<Box3D>& boxes, const float* prompt_boxes, const int* prompt_group, int num_prompts,
                  const Mat3& K_cam, const Mat4& T_l2c, int img_w, int img_h, double link_iou,
                  const int* box_prompt, PromptLink& out);

// IoU of two xyxy boxes (continuous coordinates; 0 when the union is empty).
double iou_xyxy(const double a[4], const double b[4]);

}  // namespace p3d
