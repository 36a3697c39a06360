#include "layers/eltwise.h"

#include "engine/kernels/activations.h"
#include "engine/kernels/eltwise.h"

namespace p3d {

Tensor relu(const Tensor& x, Ctx& ctx) {
    Tensor y = ctx.arena.alloc(x.shape());
    relu_f32(x.numel(), x.data(), y.data());
    return y;
}

Tensor add(const Tensor& a, const Tensor& b, Ctx& ctx, Act act) {
    P3D_CHECK(a.shape() == b.shape(), "add: shapes ", a.shape().to_string(), " and ", b.shape().to_string(), " differ");
    Tensor y = ctx.arena.alloc(a.shape());
    add_f32(a.numel(), a.data(), b.data(), act, y.data());
    return y;
}

Tensor concat_channels(const Tensor* xs, int k, Ctx& ctx) {
    constexpr int kMax = 16;  // fixed arrays: no heap allocation per call
    P3D_CHECK(k >= 1 && k <= kMax, "concat: 1..", kMax, " inputs, got ", k);
    const Tensor& x0 = xs[0];
    P3D_CHECK(x0.ndim() == 4, "concat expects [N, C, H, W], got ", x0.shape().to_string());
    const float* ptrs[kMax];
    int64_t cs[kMax];
    int64_t ctot = 0;
    for (int j = 0; j < k; ++j) {
        const Tensor& t = xs[j];
        P3D_CHECK(t.ndim() == 4 && t.dim(0) == x0.dim(0) && t.dim(2) == x0.dim(2) && t.dim(3) == x0.dim(3),
                  "concat: input ", j, " ", t.shape().to_string(), " does not match ", x0.shape().to_string(),
                  " outside the channel dim");
        ptrs[j] = t.data();
        cs[j] = t.dim(1);
        ctot += cs[j];
    }
    Tensor y = ctx.arena.alloc({x0.dim(0), ctot, x0.dim(2), x0.dim(3)});
    concat_channels_nchw_f32(x0.dim(0), x0.dim(2) * x0.dim(3), k, ptrs, cs, y.data());
    return y;
}

}  // namespace p3d
