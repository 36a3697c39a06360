#pragma once
// Overlaps used by the KITTI protocol (docs/eval.md), in double precision with exact
// convex clipping, so boxes that share edges or coincide get their true IoU (the original CUDA
// kernel can return 0.33 or 0 for identical boxes; docs/eval.md).
#include <array>

namespace p3d::eval {

// Axis-aligned 2D box x1 y1 x2 y2 (pixels).
using Box2D = std::array<double, 4>;

// Rotated rectangle in the camera x-z plane: centre (x, z), extent l along the rotated local
// axis a, w along b, angle ry; corners (x + cos*a + sin*b, z - sin*a + cos*b) for a = +-l/2, b = +-w/2.
struct BevBox {
    double x = 0, z = 0, l = 0, w = 0, ry = 0;
};

// 3D box as the KITTI evaluator sees it: bottom centre (x, y, z) in camera coords (y down),
// dims l h w, angle ry; spans y in [y - h, y].
struct Box3D {
    double x = 0, y = 0, z = 0, l = 0, h = 0, w = 0, ry = 0;
    BevBox bev() const { return {x, z, l, w, ry}; }
};

// intersection / union, no +1; 0 when there is no overlap or a box is empty.
double iou_2d(const Box2D& a, const Box2D& b);
// intersection / area(det): DontCare overlap of a detection (criterion 0 of the original).
double overlap_over_first(const Box2D& det, const Box2D& dc);

// The 4 corners in the order of the original kernel.
std::array<std::array<double, 2>, 4> bev_corners(const BevBox& b);
// Area of the intersection of two rotated rectangles (convex polygon clipping).
double bev_intersection(const BevBox& a, const BevBox& b);
double iou_bev(const BevBox& a, const BevBox& b);
// BEV intersection x vertical overlap over the union of volumes.
double iou_3d(const Box3D& a, const Box3D& b);

}  // namespace p3d::eval
