// Fused multi-head attention. Phase 1 packs K^T per (batch, head) into [dh, lk_pad] panels (lk
// padded to the vector width) so that the scores of a query are FMAs vectorised over keys. Phase
// 2 takes blocks of kQB queries per (batch, head): scores for the block, mask + softmax per row
// (engine/kernels/softmax.h), then P V vectorised over the head dim. Blocks share the panel loads
// (scores) and the V row loads (P V) across the kQB queries.
#include "engine/kernels/attention.h"

#include <cassert>
#include <cmath>
#include <limits>
#include <vector>

#include "engine/kernels/softmax.h"
#include "engine/parallel.h"
#include "engine/simd.h"

namespace p3d {

using simd::Vec;
static constexpr int W = Vec::W;
// Queries per block and vectors per head-dim slice: kQB x kNV accumulators + kNV loads must fit
// the register file (32 zmm with AVX-512, 16 ymm with AVX2). Loops run over the constant kQB
// (tail blocks repeat a valid query and drop its result), so the accumulators stay in registers.
static constexpr int kQB = W == 16 ? 8 : 6;
static constexpr int kNV = 2;

static int64_t pad_lk(int64_t lk) { return (lk + W - 1) / W * W; }

size_t mha_scratch_floats(const MhaShape& s, int threads) {
    const int64_t lkp = pad_lk(s.lk);
    return (size_t)(s.batch * s.heads * s.dh * lkp) + (size_t)threads * kQB * lkp + 64;
}

namespace {

// scores[r][0..lkp) = scale * sum_t q_r[t] * kt[t][.] for the kQB queries of a block.
void qk_block(const float* const* qr, const float* kt, int64_t dh, int64_t lkp, float scale, float* sc) {
    const Vec sv = Vec::set1(scale);
    for (int64_t j = 0; j < lkp; j += W) {
        Vec acc[kQB];
        for (int r = 0; r < kQB; ++r) acc[r] = Vec::zero();
        for (int64_t t = 0; t < dh; ++t) {
            const Vec kv = Vec::load(kt + t * lkp + j);
            for (int r = 0; r < kQB; ++r) acc[r] = fma(Vec::set1(qr[r][t]), kv, acc[r]);
        }
        for (int r = 0; r < kQB; ++r) (acc[r] * sv).store(sc + r * lkp + j);
    }
}

// o_r[t0 .. t0+len) = sum_j p_r[j] * v[j][t0 ..] for the first nq queries; len <= NV * W.
template <int NV>
void pv_slice(int nq, const float* sc, int64_t lkp, const float* v, int64_t v_st, int64_t lk, int64_t t0,
              int64_t len, float* const* orow) {
    // (fully unrolled: otherwise GCC 12 keeps the accumulators on the stack, a store per FMA)
    Vec acc[kQB][NV];
#pragma GCC unroll 8
    for (int r = 0; r < kQB; ++r)
#pragma GCC unroll 2
        for (int c = 0; c < NV; ++c) acc[r][c] = Vec::zero();
    const int last = (int)(len - (int64_t)(NV - 1) * W);  // lanes of the last vector
    for (int64_t j = 0; j < lk; ++j) {
        const float* vr = v + j * v_st + t0;
        Vec vv[NV];
#pragma GCC unroll 2
        for (int c = 0; c < NV; ++c) vv[c] = c + 1 < NV ? Vec::load(vr + c * W) : Vec::load_n(vr + c * W, last);
#pragma GCC unroll 8
        for (int r = 0; r < kQB; ++r) {
            const Vec p = Vec::set1(sc[r * lkp + j]);
#pragma GCC unroll 2
            for (int c = 0; c < NV; ++c) acc[r][c] = fma(p, vv[c], acc[r][c]);
        }
    }
#pragma GCC unroll 8
    for (int r = 0; r < kQB; ++r)
#pragma GCC unroll 2
        for (int c = 0; c < NV; ++c) {
            if (r >= nq) continue;
            if (c + 1 < NV)
                acc[r][c].store(orow[r] + t0 + c * W);
            else
                acc[r][c].store_n(orow[r] + t0 + c * W, last);
        }
}

}  // namespace

void mha_f32(const MhaShape& s, const float* q, const float* k, const float* v, const float* key_pad,
             const float* bias, float* o, float* scratch, int threads) {
    const int64_t B = s.batch, H = s.heads, lq = s.lq, lk = s.lk, dh = s.dh, lkp = pad_lk(lk);
    if (B == 0 || lq == 0) return;
    float* panels = scratch;
    float* scores = scratch + B * H * dh * lkp;
    // Phase 1: K^T panels, zero in the padded key columns.
    parallel_for(B * H, [&](int64_t bh) {
        const int64_t b = bh / H, h = bh % H;
        float* kt = panels + bh * dh * lkp;
        for (int64_t j = 0; j < lk; ++j) {
            const float* kr = k + b * s.k_sb + j * s.k_st + h * dh;
            for (int64_t t = 0; t < dh; ++t) kt[t * lkp + j] = kr[t];
        }
        for (int64_t t = 0; t < dh; ++t)
            for (int64_t j = lk; j < lkp; ++j) kt[t * lkp + j] = 0.f;
    });
    const int64_t nqb = (lq + kQB - 1) / kQB;
    const float ninf = -std::numeric_limits<float>::infinity();
    // Phase 2: one (b, h, query block) per item; scores live in the running thread's scratch row.
    parallel_for(B * H * nqb, [&](int64_t it) {
        const int64_t bh = it / nqb, qb = it % nqb, b = bh / H, h = bh % H;
        const int tid = thread_index();
        assert(tid < threads);
        float* sc = scores + (int64_t)tid * kQB * lkp;
        const int64_t i0 = qb * kQB;
        const int nq = (int)(lq - i0 < kQB ? lq - i0 : kQB);
        const float* qr[kQB];
        float* orow[kQB];
        for (int r = 0; r < kQB; ++r) {
            const int64_t i = i0 + (r < nq ? r : 0);
            qr[r] = q + b * s.q_sb + i * s.q_st + h * dh;
            orow[r] = o + b * s.o_sb + i * s.o_st + h * dh;
        }
        qk_block(qr, panels + bh * dh * lkp, dh, lkp, s.scale, sc);
        for (int r = 0; r < nq; ++r) {
            float* row = sc + r * lkp;
            if (bias) {
                const float* br = bias + (i0 + r) * lk;
                for (int64_t j = 0; j < lk; ++j) row[j] += br[j];
            }
            if (key_pad) {
                const float* kp = key_pad + b * lk;
                for (int64_t j = 0; j < lk; ++j)
                    if (kp[j] != 0.f) row[j] = ninf;
            }
            softmax_row_inplace_f32(lk, row);
        }
        const float* vb = v + b * s.v_sb + h * dh;
        for (int64_t t0 = 0; t0 < dh; t0 += kNV * W) {
            const int64_t len = dh - t0 < kNV * W ? dh - t0 : kNV * W;
            if (len > W)
                pv_slice<2>(nq, sc, lkp, vb, s.v_st, lk, t0, len, orow);
            else
                pv_slice<1>(nq, sc, lkp, vb, s.v_st, lk, t0, len, orow);
        }
    });
}

void mha_f32_ref(const MhaShape& s, const float* q, const float* k, const float* v, const float* key_pad,
                 const float* bias, float* o) {
    const int64_t dh = s.dh;
    std::vector<double> sc((size_t)s.lk);
    for (int64_t b = 0; b < s.batch; ++b)
        for (int64_t h = 0; h < s.heads; ++h)
            for (int64_t i = 0; i < s.lq; ++i) {
                const float* qi = q + b * s.q_sb + i * s.q_st + h * dh;
                double m = -std::numeric_limits<double>::infinity();
                for (int64_t j = 0; j < s.lk; ++j) {
                    const float* kj = k + b * s.k_sb + j * s.k_st + h * dh;
                    double d = 0;
                    for (int64_t t = 0; t < dh; ++t) d += (double)qi[t] * (double)kj[t];
                    d *= (double)s.scale;
                    if (bias) d += (double)bias[i * s.lk + j];
                    if (key_pad && key_pad[b * s.lk + j] != 0.f) d = -std::numeric_limits<double>::infinity();
                    sc[(size_t)j] = d;
                    m = d > m ? d : m;
                }
                float* oi = o + b * s.o_sb + i * s.o_st + h * dh;
                if (m == -std::numeric_limits<double>::infinity()) {
                    for (int64_t t = 0; t < dh; ++t) oi[t] = 0.f;
                    continue;
                }
                double z = 0;
                for (int64_t j = 0; j < s.lk; ++j) z += std::exp(sc[(size_t)j] - m);
                for (int64_t t = 0; t < dh; ++t) {
                    double acc = 0;
                    for (int64_t j = 0; j < s.lk; ++j)
                        acc += std::exp(sc[(size_t)j] - m) / z * (double)v[b * s.v_sb + j * s.v_st + h * dh + t];
                    oi[t] = (float)acc;
                }
            }
}

}  // namespace p3d
