#pragma once
// Voxel pooling fused with the outer product of BEVHeight's lift step, over a precomputed CSR
// list of frustum points per BEV cell:
//   bev[c, v] = sum_{k in [off[v], off[v+1])} prob[pt[k]] * ctx[c, pix[k]]
// prob [P] (P = D*H*W), ctx [C, HW], bev [C, V]. Each cell is summed by one thread in list order.
#include <cstdint>

namespace p3d {

struct VoxelPoolShape {
    int64_t P = 0;   // frustum points (D*H*W)
    int64_t HW = 0;  // context columns
    int64_t C = 0;   // channels
    int64_t V = 0;   // BEV cells (Y*X)
};

// ctx_t: caller scratch of HW*C floats (the context transposed to [HW, C], so a point's C
// features are contiguous). Writes every bev element (empty cells get 0).
void voxel_pool_csr_f32(const VoxelPoolShape& s, const int32_t* off, const int32_t* pt, const int32_t* pix,
                        const float* prob, const float* ctx, float* ctx_t, float* bev);

// Naive twin: materialises feat [P, C] = prob[p] * ctx[c, p mod HW], then scatter-adds point by
// point (ascending p) into bev (zeroed first). voxel[p] = cell of point p or -1 (dropped).
// feat_scratch: P*C floats.
void voxel_pool_f32_ref(const VoxelPoolShape& s, const int32_t* voxel, const float* prob, const float* ctx,
                        float* feat_scratch, float* bev);

}  // namespace p3d
