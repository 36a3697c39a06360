#pragma once
// Lift-splat for a FIXED roadside camera: the voxel id of every frustum point depends only on the
// calibration, so it is computed once (build_frustum_plan) and reused for every frame.
// voxel_pool_fused then computes
//     BEV[b, c, y, x] = sum_{(d,h,w) in cell (y,x)} P[b, d, h, w] * context[b, c, h, w]
// without ever materialising the [C, D, H, W] lifted tensor. The sum over a cell runs in
// ascending frustum-point order p = (d*H + h)*W + w, by one thread, so the result is
// bit-identical for any thread count. It equals BEVHeight's voxel pooling (a plain sum; z only
// filters) up to float summation order.
#include <cstdint>
#include <vector>

#include "engine/ctx.h"
#include "engine/tensor.h"
#include "pro3d/models/bev/geometry.h"

namespace p3d {

struct FrustumPlan {
    int D = 0, H = 0, W = 0;  // frustum (height bins, feature rows, feature columns)
    int X = 0, Y = 0;         // BEV cells (columns = ego x, rows = ego y)
    // CSR over BEV cells v = y * X + x: the points of cell v are entries [offsets[v], offsets[v+1]).
    std::vector<int32_t> offsets;  // [Y*X + 1]
    std::vector<int32_t> point;    // [kept] frustum point p = (d*H + h)*W + w, ascending per cell
    std::vector<int32_t> pixel;    // [kept] h*W + w (= p mod H*W), the context column
    int64_t kept() const { return (int64_t)point.size(); }
};

// Lifts the frustum with compute_geometry and bins it (VoxelIndexer).
FrustumPlan build_frustum_plan(const CameraModel& cam, const Mat4& ida, const Mat4& bda,
                               const BevGridConfig& g);
// Same, from given ego points xyz [D, H, W, 3] (goldens feed the reference geometry here).
FrustumPlan build_frustum_plan_from_points(const float* xyz, int D, int H, int W, const BevGridConfig& g);

// height_prob [B, D, H, W] (softmax over D), context [B, C, H, W] -> BEV [B, C, Y, X] from ctx.arena.
// One plan for every batch item (one fixed camera), or one plan per item.
Tensor voxel_pool_fused(const Tensor& height_prob, const Tensor& context, const FrustumPlan& plan, Ctx& ctx);
Tensor voxel_pool_fused(const Tensor& height_prob, const Tensor& context,
                        const std::vector<const FrustumPlan*>& plans, Ctx& ctx);

}  // namespace p3d
