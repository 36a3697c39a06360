#include "engine/kernels/voxel_pool.h"

#include <algorithm>
#include <cstring>

#include "engine/parallel.h"
#include "engine/simd.h"

namespace p3d {

namespace {

using V = simd::Vec;
constexpr int kW = V::W;
constexpr int kMaxVec = 8;             // channel block = up to 8 vectors (8 * 16 = 128 with AVX-512)
constexpr int kBlock = kMaxVec * kW;

// One BEV cell, channels [c0, c0 + nb): acc = sum_k prob[pt[k]] * ctx_t[pix[k], c0 + c].
inline void pool_cell_block(int64_t C, int64_t c0, int nb, int32_t kb, int32_t ke, const int32_t* pt,
                            const int32_t* pix, const float* prob, const float* ctx_t, float* acc_out) {
    V acc[kMaxVec];
    const int nfull = nb / kW, rem = nb % kW, nvec = nfull + (rem ? 1 : 0);
    for (int j = 0; j < nvec; ++j) acc[j] = V::zero();
    for (int32_t k = kb; k < ke; ++k) {
        const V p = V::set1(prob[pt[k]]);
        const float* row = ctx_t + (int64_t)pix[k] * C + c0;
        for (int j = 0; j < nfull; ++j) acc[j] = acc[j] + p * V::load(row + j * kW);
        if (rem) acc[nfull] = acc[nfull] + p * V::load_n(row + nfull * kW, rem);
    }
    for (int j = 0; j < nfull; ++j) acc[j].store(acc_out + j * kW);
    if (rem) acc[nfull].store_n(acc_out + nfull * kW, rem);
}

}  // namespace

void voxel_pool_csr_f32(const VoxelPoolShape& s, const int32_t* off, const int32_t* pt, const int32_t* pix,
                        const float* prob, const float* ctx, float* ctx_t, float* bev) {
    const int64_t C = s.C, HW = s.HW, V_ = s.V;
    // ctx [C, HW] -> ctx_t [HW, C], in tiles of 64 columns (each output row written by one thread)
    parallel_for_range(HW, 64, [&](int64_t b, int64_t e) {
        for (int64_t c = 0; c < C; ++c) {
            const float* src = ctx + c * HW;
            for (int64_t i = b; i < e; ++i) ctx_t[i * C + c] = src[i];
        }
    });
    // Cells in chunks of 256; a chunk's 256 consecutive cells share the cache lines of bev rows.
    parallel_for_range(V_, 256, [&](int64_t vb, int64_t ve) {
        alignas(64) float acc[kBlock];
        for (int64_t v = vb; v < ve; ++v) {
            const int32_t kb = off[v], ke = off[v + 1];
            if (kb == ke) {
                for (int64_t c = 0; c < C; ++c) bev[c * V_ + v] = 0.f;
                continue;
            }
            for (int64_t c0 = 0; c0 < C; c0 += kBlock) {
                const int nb = (int)std::min<int64_t>(kBlock, C - c0);
                pool_cell_block(C, c0, nb, kb, ke, pt, pix, prob, ctx_t, acc);
                for (int c = 0; c < nb; ++c) bev[(c0 + c) * V_ + v] = acc[c];
            }
        }
    });
}

void voxel_pool_f32_ref(const VoxelPoolShape& s, const int32_t* voxel, const float* prob, const float* ctx,
                        float* feat, float* bev) {
    const int64_t C = s.C, HW = s.HW;
    for (int64_t p = 0; p < s.P; ++p)
        for (int64_t c = 0; c < C; ++c) feat[p * C + c] = prob[p] * ctx[c * HW + p % HW];
    std::fill(bev, bev + C * s.V, 0.f);
    for (int64_t p = 0; p < s.P; ++p) {
        const int32_t v = voxel[p];
        if (v < 0) continue;
        for (int64_t c = 0; c < C; ++c) bev[c * s.V + v] += feat[p * C + c];
    }
}

}  // namespace p3d
