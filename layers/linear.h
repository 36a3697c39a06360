#pragma once
// Linear layer (nn.Linear): y = act(x W^T + b), with W packed once at load.
#include <cstdint>
#include <string>

#include "engine/ctx.h"
#include "engine/kernels/gemm.h"
#include "weights_io/weight_store.h"

namespace p3d {

struct Linear {
    int64_t in = 0, out = 0;
    Act act = Act::none;
    PackedB w;    // nn.Linear weight [out, in], packed as B = W^T [in, out]
    Tensor bias;  // [out] (zeros without bias)

    // Reads `prefix.weight` [out, in] (and `prefix.bias` [out] if has_bias).
    void load(WeightStore& ws, const std::string& prefix, int64_t in, int64_t out, bool has_bias,
              Act act = Act::none);
    // Same, from weights already in memory (e.g. a BN1d folded in by the caller): w [out, in], b [out] or null.
    void load_raw(const float* w, const float* b, int64_t in, int64_t out, Act act = Act::none);
    // x [..., in] -> [..., out] (any number of leading dims, at least 1 dim).
    Tensor forward(const Tensor& x, Ctx& ctx) const;
    // Into caller memory: x [M, in] rows (stride lda), y [M, out] rows (stride ldy).
    void forward_rows(int64_t m, const float* x, int64_t lda, float* y, int64_t ldy) const;
};

}  // namespace p3d
