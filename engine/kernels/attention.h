#pragma once
// Fused multi-head scaled dot-product attention, float32.
//   for each batch b, head h, query i:
//     s[j] = scale * <q[b,i,h], k[b,j,h]> + bias[i,j] + (key_pad[b,j] != 0 ? -inf : 0)
//     o[b,i,h] = sum_j softmax(s)[j] * v[b,j,h]
// q/k/v/o are token-major with heads packed head-major in the channels: element t of head h of token
// i in batch b lives at p[b*sb + i*st + h*dh + t] (batch-first [B, L, C]: sb = L*C, st = C;
// sequence-first [L, B, C]: sb = C, st = B*C). A query whose keys are all masked gets o = 0.
// Each (b, h, block of queries) is one work item with a fixed summation order: bit-identical for any
// thread count.
#include <cstddef>
#include <cstdint>

namespace p3d {

struct MhaShape {
    int64_t batch = 1, heads = 1, lq = 0, lk = 0, dh = 0;
    int64_t q_sb = 0, q_st = 0, k_sb = 0, k_st = 0, v_sb = 0, v_st = 0, o_sb = 0, o_st = 0;
    float scale = 1.f;
};

// Floats of scratch mha_f32 needs for `threads` OpenMP threads (K^T panels + per-thread scores).
size_t mha_scratch_floats(const MhaShape& s, int threads);

// key_pad [batch, lk] (nonzero = padding) or null; bias [lq, lk] additive (-inf allowed) or null.
void mha_f32(const MhaShape& s, const float* q, const float* k, const float* v, const float* key_pad,
             const float* bias, float* o, float* scratch, int threads);
void mha_f32_ref(const MhaShape& s, const float* q, const float* k, const float* v, const float* key_pad,
                 const float* bias, float* o);

}  // namespace p3d
