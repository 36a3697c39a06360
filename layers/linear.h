#pragma once
// Linear layer (nn.Linear): y = act(x W^T + b), with W packed once at load.
#include <cstdint>
#include <string>

#include "engine/ctx.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/gemm_f16_neon.h"
#include "engine/pack_options.h"
#include "weights_io/weight_store.h"

namespace p3d {

struct Linear {
    int64_t in = 0, out = 0;
    Act act = Act::none;
    PackedB w;    // nn.Linear weight [out, in], packed as B = W^T [in, out] (fp32, fp16 or bf16)
#ifdef P3D_HAVE_GEMM_F16
    PackedBH wh;  // Precision::fp16fma: W^T as gemm_pack_b_h's fp16 panels (then `w` is empty)
#endif
    Tensor bias;  // [out] (zeros without bias)

    // Reads `prefix.weight` [out, in] (and `prefix.bias` [out] if has_bias); packs the weight in
    // ws.precision (layers/precision.h; fp16fma: gemm_pack_b_h, run by gemm_f16_packed).
    void load(WeightStore& ws, const std::string& prefix, int64_t in, int64_t out, bool has_bias,
              Act act = Act::none);
    // Same, from weights already in memory (e.g. a BN1d folded in by the caller): w [out, in], b [out] or null.
    void load_raw(const float* w, const float* b, int64_t in, int64_t out, Act act = Act::none,
                  Precision prec = Precision::fp32);
    // x [..., in] -> [..., out] (any number of leading dims, at least 1 dim).
    Tensor forward(const Tensor& x, Ctx& ctx) const;
    // Into caller memory: x [M, in] rows (stride lda), y [M, out] rows (stride ldy).
    void forward_rows(int64_t m, const float* x, int64_t lda, float* y, int64_t ldy) const;
};

// down(up(x)) (a transformer FFN: up = [in -> hidden] with its act, down = [hidden -> out]) over
// blocks of 112 rows, one block per job: each block's hidden rows live in the thread's scratch
// (row stride kept off multiples of 4 KiB) and stay in cache for `down`, instead of a
// [rows, hidden] tensor written to memory and read back (DINO's encoder: 225 MB per layer,
// 0.92-0.96x the time). Bit-identical to down.forward(up.forward(x)); under 8 blocks per thread
// (DINO's 900 decoder queries) it runs them unfused.
Tensor feed_forward(const Linear& up, const Linear& down, const Tensor& x, Ctx& ctx);

}  // namespace p3d
