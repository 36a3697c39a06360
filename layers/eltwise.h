#pragma once
// Parameter-free element-wise layers: ReLU, add (+ReLU), concat along channels.
#include "engine/ctx.h"
#include "engine/kernels/act.h"

namespace p3d {

// y = relu(x), any shape (relu_f32 of engine/kernels/activations.h).
Tensor relu(const Tensor& x, Ctx& ctx);
// y = act(a + b); a and b of the same shape (no broadcasting).
Tensor add(const Tensor& a, const Tensor& b, Ctx& ctx, Act act = Act::none);
// xs[k] [N, C_k, H, W] -> [N, sum C_k, H, W] (torch.cat(xs, dim=1)); k in 1..16.
Tensor concat_channels(const Tensor* xs, int k, Ctx& ctx);

}  // namespace p3d
