#include "layers/activations.h"

#include <limits>

#include "engine/kernels/activations.h"
#include "engine/kernels/softmax.h"

namespace p3d {

Tensor gelu(const Tensor& x, Ctx& ctx) {
    Tensor y = ctx.arena.alloc(x.shape());
    gelu_f32(x.numel(), x.data(), y.data());
    return y;
}

Tensor softmax(const Tensor& x, Ctx& ctx, const Tensor* mask, MaskKind kind) {
    P3D_CHECK(x.ndim() >= 1, "softmax of a 0-d tensor");
    const int64_t n = x.dim(-1), rows = n ? x.numel() / n : 0;
    Tensor y = ctx.arena.alloc(x.shape());
    if (rows == 0) return y;
    const float* add = nullptr;
    int64_t add_rows = 1;
    Tensor tmp;
    if (mask) {
        // The mask's shape must be a suffix of x's (it is broadcast over the leading dims).
        bool suffix = mask->ndim() >= 1 && mask->ndim() <= x.ndim();
        for (int i = 1; suffix && i <= mask->ndim(); ++i) suffix = mask->dim(-i) == x.dim(-i);
        P3D_CHECK(suffix, "softmax mask ", mask->shape().to_string(), " does not broadcast to ", x.shape().to_string());
        add_rows = mask->numel() / n;
        if (kind == MaskKind::boolean) {
            tmp = ctx.arena.alloc(mask->shape());
            const float ninf = -std::numeric_limits<float>::infinity();
            for (int64_t i = 0; i < mask->numel(); ++i) tmp.data()[i] = mask->data()[i] != 0.f ? ninf : 0.f;
            add = tmp.data();
        } else {
            add = mask->data();
        }
    }
    softmax_rows_f32(rows, n, x.data(), add, add_rows, y.data());
    return y;
}

}  // namespace p3d
