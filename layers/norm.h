#pragma once
// LayerNorm (nn.LayerNorm over the last dim) and GroupNorm (nn.GroupNorm), eval semantics.
#include <cstdint>
#include <string>

#include "engine/ctx.h"
#include "weights_io/weight_store.h"

namespace p3d {

struct LayerNorm {
    int64_t d = 0;
    float eps = 1e-5f;
    Tensor weight, bias;  // [d] each (undefined when not affine)

    // Reads prefix.weight / prefix.bias [d] when affine (nn.LayerNorm(elementwise_affine=True)).
    void load(WeightStore& ws, const std::string& prefix, int64_t d, float eps = 1e-5f, bool affine = true);
    // x [..., d] -> [..., d]
    Tensor forward(const Tensor& x, Ctx& ctx) const;
    // norm(x + residual): the post-norm residual block in one pass. x, residual [..., d].
    Tensor forward_add(const Tensor& x, const Tensor& residual, Ctx& ctx) const;
    // In place on caller rows: x [rows, d].
    void forward_rows_inplace(int64_t rows, float* x) const;
};

struct GroupNorm {
    int64_t groups = 0, c = 0;
    float eps = 1e-5f;
    Tensor weight, bias;  // [c] each (undefined when not affine)

    void load(WeightStore& ws, const std::string& prefix, int64_t groups, int64_t c, float eps = 1e-5f,
              bool affine = true);
    // x [N, C, *] (any number of spatial dims, at least 2 dims) -> same shape
    Tensor forward(const Tensor& x, Ctx& ctx) const;
};

}  // namespace p3d
