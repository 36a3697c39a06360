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
    // Tiles of kTile consecutive cells: accumulate [kTile, channel block] locally, then write each
    // channel's kTile outputs as one contiguous run. Why: writing bev[c * V + v] cell by cell
    // touches C lines V*4 bytes apart, which alias to one cache set (V*4 is a multiple of 4 KiB)
    // and thrash L1/L2 (measured 20x slower at 256x256).
    constexpr int64_t kTile = 32;
    const int64_t ntiles = (V_ + kTile - 1) / kTile;
    parallel_for_range(ntiles, 4, [&](int64_t tb, int64_t te) {
        alignas(64) float tile[kTile * kBlock];
        for (int64_t ti = tb; ti < te; ++ti) {
            const int64_t v0 = ti * kTile, nv = std::min<int64_t>(kTile, V_ - v0);
            for (int64_t c0 = 0; c0 < C; c0 += kBlock) {
                const int nb = (int)std::min<int64_t>(kBlock, C - c0);
                for (int64_t j = 0; j < nv; ++j) {
                    const int32_t kb = off[v0 + j], ke = off[v0 + j + 1];
                    float* acc = tile + j * kBlock;
                    if (kb == ke) std::fill(acc, acc + nb, 0.f);
                    else pool_cell_block(C, c0, nb, kb, ke, pt, pix, prob, ctx_t, acc);
                }
                for (int c = 0; c < nb; ++c) {
                    float* dst = bev + (c0 + c) * V_ + v0;
                    for (int64_t j = 0; j < nv; ++j) dst[j] = tile[j * kBlock + c];
                }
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
