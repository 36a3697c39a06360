#include "pro3d/models/bev/voxel_pool.h"

#include "engine/check.h"
#include "engine/kernels/voxel_pool.h"

namespace p3d {

FrustumPlan build_frustum_plan_from_points(const float* xyz, int D, int H, int W, const BevGridConfig& g) {
    FrustumPlan plan;
    plan.D = D;
    plan.H = H;
    plan.W = W;
    plan.X = g.nx();
    plan.Y = g.ny();
    const int64_t P = (int64_t)D * H * W, V = (int64_t)plan.X * plan.Y, HW = (int64_t)H * W;
    VoxelIndexer vox(g);
    std::vector<int32_t> cell(P);
    plan.offsets.assign(V + 1, 0);
    for (int64_t p = 0; p < P; ++p) {
        cell[p] = vox(xyz + p * 3);
        if (cell[p] >= 0) ++plan.offsets[cell[p] + 1];
    }
    for (int64_t v = 0; v < V; ++v) plan.offsets[v + 1] += plan.offsets[v];
    const int64_t kept = plan.offsets[V];
    plan.point.resize(kept);
    plan.pixel.resize(kept);
    std::vector<int32_t> fill(plan.offsets.begin(), plan.offsets.end() - 1);
    // ascending p inside every cell: the fixed summation order of the pooling
    for (int64_t p = 0; p < P; ++p) {
        if (cell[p] < 0) continue;
        int32_t k = fill[cell[p]]++;
        plan.point[k] = (int32_t)p;
        plan.pixel[k] = (int32_t)(p % HW);
    }
    return plan;
}

FrustumPlan build_frustum_plan(const CameraModel& cam, const Mat4& ida, const Mat4& bda, const BevGridConfig& g) {
    g.validate("BEV grid config");
    const int D = g.depth(), H = g.fh(), W = g.fw();
    std::vector<float> xyz((size_t)D * H * W * 3);
    compute_geometry(cam, ida, bda, g, xyz.data());
    return build_frustum_plan_from_points(xyz.data(), D, H, W, g);
}

// plans[b * step]: step 0 = one plan for every batch item (no per-frame vector needed).
static Tensor pool_impl(const Tensor& prob, const Tensor& context, const FrustumPlan* const* plans, size_t nplans,
                        int step, Ctx& ctx) {
    P3D_CHECK(prob.ndim() == 4 && context.ndim() == 4, "voxel_pool_fused expects prob [B, D, H, W] and context [B, C, H, W], got ",
              prob.shape().to_string(), " and ", context.shape().to_string());
    const int64_t B = prob.dim(0), D = prob.dim(1), H = prob.dim(2), W = prob.dim(3), C = context.dim(1);
    P3D_CHECK(context.dim(0) == B && context.dim(2) == H && context.dim(3) == W, "context ",
              context.shape().to_string(), " does not match prob ", prob.shape().to_string());
    P3D_CHECK(step == 0 || (int64_t)nplans == B, "need one frustum plan per batch item: ", nplans, " for B = ", B);
    const FrustumPlan& p0 = *plans[0];
    for (int64_t b = 0; b < (step ? B : 1); ++b) {
        const FrustumPlan* p = plans[b];
        P3D_CHECK(p && p->D == D && p->H == H && p->W == W, "frustum plan [", p ? p->D : 0, ", ", p ? p->H : 0, ", ",
                  p ? p->W : 0, "] does not match prob ", prob.shape().to_string());
        P3D_CHECK(p->X == p0.X && p->Y == p0.Y, "frustum plans of one batch must share the BEV grid");
    }
    Tensor out = ctx.arena.alloc({B, C, p0.Y, p0.X});
    Tensor ctx_t = ctx.arena.alloc({H * W, C});
    VoxelPoolShape s{D * H * W, H * W, C, (int64_t)p0.Y * p0.X};
    for (int64_t b = 0; b < B; ++b) {
        const FrustumPlan& p = *plans[b * step];
        voxel_pool_csr_f32(s, p.offsets.data(), p.point.data(), p.pixel.data(), prob.data() + b * s.P,
                           context.data() + b * C * s.HW, ctx_t.data(), out.data() + b * C * s.V);
    }
    return out;
}

Tensor voxel_pool_fused(const Tensor& prob, const Tensor& context, const std::vector<const FrustumPlan*>& plans,
                        Ctx& ctx) {
    P3D_CHECK(!plans.empty(), "voxel_pool_fused: no frustum plan");
    return pool_impl(prob, context, plans.data(), plans.size(), 1, ctx);
}

Tensor voxel_pool_fused(const Tensor& prob, const Tensor& context, const FrustumPlan& plan, Ctx& ctx) {
    const FrustumPlan* p = &plan;
    return pool_impl(prob, context, &p, 1, 0, ctx);
}

}  // namespace p3d
