// Fused voxel pooling vs its naive twin (materialised outer product + scatter-add) on awkward
// shapes, thread-count determinism, the full-size plan, and no per-frame allocation.
#include <catch.hpp>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "engine/kernels/voxel_pool.h"
#include "engine/parallel.h"
#include "pro3d/models/bev/preprocess.h"
#include "pro3d/models/bev/voxel_pool.h"
#include "pro3d/models/data/camera.h"

using namespace p3d;

namespace {

struct Case {
    int D, H, W, C, V;
    double drop;  // fraction of points outside the grid
};

// A plan with random cells (ascending point order per cell) and the matching per-point cells.
FrustumPlan random_plan(const Case& k, std::mt19937& rng, std::vector<int32_t>& cell_of) {
    const int64_t P = (int64_t)k.D * k.H * k.W;
    std::uniform_int_distribution<int> cd(0, k.V - 1);
    std::uniform_real_distribution<double> u(0, 1);
    cell_of.resize(P);
    // cluster points into few cells sometimes, to get long lists
    for (int64_t p = 0; p < P; ++p) cell_of[p] = u(rng) < k.drop ? -1 : (u(rng) < 0.3 ? 0 : cd(rng));
    FrustumPlan plan;
    plan.D = k.D, plan.H = k.H, plan.W = k.W, plan.X = k.V, plan.Y = 1;
    plan.offsets.assign(k.V + 1, 0);
    for (int64_t p = 0; p < P; ++p)
        if (cell_of[p] >= 0) ++plan.offsets[cell_of[p] + 1];
    for (int v = 0; v < k.V; ++v) plan.offsets[v + 1] += plan.offsets[v];
    std::vector<int32_t> fill(plan.offsets.begin(), plan.offsets.end() - 1);
    plan.point.resize(plan.offsets[k.V]);
    plan.pixel.resize(plan.offsets[k.V]);
    for (int64_t p = 0; p < P; ++p)
        if (cell_of[p] >= 0) {
            int32_t i = fill[cell_of[p]]++;
            plan.point[i] = (int32_t)p;
            plan.pixel[i] = (int32_t)(p % ((int64_t)k.H * k.W));
        }
    return plan;
}

}  // namespace

TEST_CASE("voxel_pool_csr_f32 matches the naive twin on awkward shapes", "[kernel]") {
    const uint32_t seed = 1234;
    INFO("seed " << seed);
    std::mt19937 rng(seed);
    std::normal_distribution<float> nd(0.f, 1.f);
    const Case cases[] = {{1, 1, 1, 1, 1, 0.0},   {1, 1, 1, 17, 3, 0.0},   {3, 5, 7, 5, 11, 0.2},
                          {7, 3, 1, 16, 4, 0.5},  {2, 9, 13, 80, 37, 0.3}, {5, 4, 6, 130, 9, 0.1},
                          {4, 6, 5, 129, 1, 0.0}, {9, 2, 3, 33, 257, 0.9}, {2, 2, 2, 3, 5, 1.0}};
    for (const Case& k : cases) {
        INFO("D " << k.D << " H " << k.H << " W " << k.W << " C " << k.C << " V " << k.V);
        std::vector<int32_t> cell;
        FrustumPlan plan = random_plan(k, rng, cell);
        const int64_t P = (int64_t)k.D * k.H * k.W, HW = (int64_t)k.H * k.W;
        std::vector<float> prob(P), ctx(k.C * HW), ctx_t(k.C * HW), feat(P * k.C), fast(k.C * k.V, 7.f),
            ref(k.C * k.V);
        for (float& x : prob) x = std::fabs(nd(rng));
        for (float& x : ctx) x = nd(rng);
        VoxelPoolShape s{P, HW, k.C, k.V};
        voxel_pool_csr_f32(s, plan.offsets.data(), plan.point.data(), plan.pixel.data(), prob.data(), ctx.data(),
                           ctx_t.data(), fast.data());
        voxel_pool_f32_ref(s, cell.data(), prob.data(), ctx.data(), feat.data(), ref.data());
        // error bound: float32 rounding of a sum scales with the sum of |terms| (same twin on |ctx|)
        std::vector<float> actx(ctx.size()), scale(ref.size());
        for (size_t i = 0; i < ctx.size(); ++i) actx[i] = std::fabs(ctx[i]);
        voxel_pool_f32_ref(s, cell.data(), prob.data(), actx.data(), feat.data(), scale.data());
        double worst = 0;
        for (size_t i = 0; i < ref.size(); ++i)
            worst = std::max(worst, std::fabs((double)fast[i] - ref[i]) / (1e-30 + scale[i]));
        CHECK(worst < 1e-6);
        // empty cells are written as exact zeros (the output was pre-filled with 7)
        for (int v = 0; v < k.V; ++v)
            if (plan.offsets[v] == plan.offsets[v + 1])
                for (int c = 0; c < k.C; ++c) CHECK(fast[(size_t)c * k.V + v] == 0.f);
    }
}

TEST_CASE("voxel_pool_fused: batch with per-item plans, and bit-identical for any thread count", "[kernel]") {
    std::mt19937 rng(99);
    std::normal_distribution<float> nd(0.f, 1.f);
    Case k{6, 5, 7, 21, 40, 0.2};
    std::vector<int32_t> c0, c1;
    FrustumPlan p0 = random_plan(k, rng, c0), p1 = random_plan(k, rng, c1);
    Tensor prob = Tensor::empty({2, k.D, k.H, k.W}), ctx_in = Tensor::empty({2, k.C, k.H, k.W});
    for (int64_t i = 0; i < prob.numel(); ++i) prob.data()[i] = std::fabs(nd(rng));
    for (int64_t i = 0; i < ctx_in.numel(); ++i) ctx_in.data()[i] = nd(rng);
    Ctx ctx;
    Tensor out = voxel_pool_fused(prob, ctx_in, {&p0, &p1}, ctx).clone();
    REQUIRE(out.shape() == Shape({2, k.C, 1, k.V}));
    // item 1 pooled alone with its plan equals the batch's second half
    Tensor one = voxel_pool_fused(prob.slice0(1, 2).clone(), ctx_in.slice0(1, 2).clone(), p1, ctx).clone();
    for (int64_t i = 0; i < one.numel(); ++i) CHECK(one.data()[i] == out.data()[one.numel() + i]);
    for (int t : {1, 2, 3}) {
        set_num_threads(t);
        Tensor again = voxel_pool_fused(prob, ctx_in, {&p0, &p1}, ctx);
        int64_t diff = 0;
        for (int64_t i = 0; i < out.numel(); ++i) diff += again.data()[i] != out.data()[i];
        CHECK(diff == 0);
    }
    set_num_threads(2);
    // contract checks
    Tensor bad = Tensor::empty({2, k.D + 1, k.H, k.W});
    CHECK_THROWS_AS(voxel_pool_fused(bad, ctx_in, p0, ctx), ShapeError);
    CHECK_THROWS_AS(voxel_pool_fused(prob, ctx_in, {&p0}, ctx), ShapeError);
}

TEST_CASE("full-size plan (90x54x96 frustum, 256x256 BEV, 80 channels): pooling is exact vs the naive twin", "[kernel]") {
    CameraModel cam = read_dair_camera("tests/data/calib/dair_intrinsic.json", "tests/data/calib/dair_l2c.json");
    PreprocessConfig pc;
    ImageAug aug = test_time_aug(pc);
    BevGridConfig g;
    FrustumPlan plan = build_frustum_plan(cam, aug.ida, mat4_identity(), g);
    REQUIRE(plan.offsets.size() == 256 * 256 + 1);
    const int64_t P = 90 * 54 * 96;
    CHECK(plan.kept() > P / 4);  // a roadside camera: most of the lower image lands in the 102 m grid
    CHECK(plan.kept() < P);
    for (size_t v = 0; v + 1 < plan.offsets.size(); ++v)
        for (int32_t i = plan.offsets[v] + 1; i < plan.offsets[v + 1]; ++i) REQUIRE(plan.point[i - 1] < plan.point[i]);
    const int C = 80;
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> ud(0.f, 1.f);
    Tensor prob = Tensor::empty({1, 90, 54, 96}), context = Tensor::empty({1, C, 54, 96});
    for (int64_t i = 0; i < prob.numel(); ++i) prob.data()[i] = ud(rng) / 45.f;
    for (int64_t i = 0; i < context.numel(); ++i) context.data()[i] = ud(rng) - 0.5f;
    Ctx ctx;
    Tensor bev = voxel_pool_fused(prob, context, plan, ctx);
    REQUIRE(bev.shape() == Shape({1, C, 256, 256}));
    // naive twin with the per-point cells
    std::vector<int32_t> cell(P, -1);
    for (size_t v = 0; v + 1 < plan.offsets.size(); ++v)
        for (int32_t i = plan.offsets[v]; i < plan.offsets[v + 1]; ++i) cell[plan.point[i]] = (int32_t)v;
    std::vector<float> feat(P * C), ref((size_t)C * 256 * 256);
    VoxelPoolShape s{P, 54 * 96, C, 256 * 256};
    voxel_pool_f32_ref(s, cell.data(), prob.data(), context.data(), feat.data(), ref.data());
    double worst = 0;
    for (size_t i = 0; i < ref.size(); ++i) worst = std::max(worst, std::fabs((double)bev.data()[i] - ref[i]));
    CHECK(worst < 1e-5);
    // second frame: no new arena blocks (the per-frame path does not allocate)
    bev = Tensor();
    const size_t blocks = ctx.arena.blocks_created();
    Tensor bev2 = voxel_pool_fused(prob, context, plan, ctx);
    CHECK(ctx.arena.blocks_created() == blocks);
}
