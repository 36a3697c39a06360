#pragma once
// Conv2d layer (+ BatchNorm folded at load, + fused activation / residual add).
#include <string>
#include <vector>

#include "engine/ctx.h"
#include "engine/kernels/conv2d.h"
#include "engine/kernels/conv2d_f16_neon.h"
#include "weights_io/weight_store.h"

namespace p3d {

// The BatchNorm that follows a conv, folded into it at load:
//   w' = w * g / sqrt(v + eps),  b' = (b - m) * g / sqrt(v + eps) + beta
struct BnSpec {
    std::string prefix;  // empty: no BN
    float eps = 1e-5f;
};

struct Conv2d {
    Conv2dGeom g;
    Act act = Act::none;
    PackedConv w;  // [cout, cin/groups, kh, kw], BN folded
#ifdef P3D_HAVE_GEMM_F16
    // Precision::fp16fma on a conv that never takes Winograd or the small-cout path: fp16 panels,
    // and every call runs conv2d_nchw_f16 (then `w` holds no direct panels).
    PackedConvH wh;
#endif
    Tensor bias;   // [cout] (zeros if the conv has no bias and no BN)

    // Reads `prefix.weight` (and `prefix.bias` if has_bias), folds `bn` if given.
    void load(WeightStore& ws, const std::string& prefix, const Conv2dGeom& geom, bool has_bias,
              const BnSpec& bn = {}, Act a = Act::none);
    // Several convs over the same input stacked along the output channels (one GEMM, one
    // Winograd input transform): prefixes[i] fills output channels [i*geom.cout, (i+1)*geom.cout).
    void load_stacked(WeightStore& ws, const std::vector<std::string>& prefixes, const Conv2dGeom& geom,
                      bool has_bias, const std::vector<BnSpec>& bns, Act a = Act::none);
    // As forward with a residual, but the sum is written over `residual`'s storage when this
    // tensor is its only owner (use_count 1) and the kernel allows it (conv2d_residual_in_place_ok):
    // a residual block then needs no third activation buffer.
    Tensor forward_onto(const Tensor& x, Ctx& ctx, Tensor&& residual) const;
    // x [N, cin, H, W] -> [N, cout, OH, OW]; residual (same shape as the output) is added before act.
    Tensor forward(const Tensor& x, Ctx& ctx, const Tensor* residual = nullptr) const;

    // Whether calls run the fp16 FMA conv (Precision::fp16fma, armv8.2 builds; above).
    bool fp16_fma() const {
#ifdef P3D_HAVE_GEMM_F16
        return wh.defined();
#else
        return false;
#endif
    }

  private:
    Conv2dShape call_shape(const Tensor& x) const;  // checks x against g
};

// Reads a BatchNorm's four tensors (weight, bias, running_mean, running_var; skips
// num_batches_tracked) and returns the per-channel scale and shift of y = x * scale + shift.
void load_bn_affine(WeightStore& ws, const std::string& prefix, int64_t c, float eps, Tensor& scale, Tensor& shift);

}  // namespace p3d
