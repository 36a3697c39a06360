#pragma once
// Elementwise activations and the last-dim softmax as layer-level functions (outputs from the arena).
// The layer-level relu(x, ctx) is in layers/eltwise.h (it calls relu_f32 of engine/kernels/activations.h).
#include "engine/ctx.h"

namespace p3d {

Tensor gelu(const Tensor& x, Ctx& ctx);  // exact erf GELU (nn.GELU() default)

// How a softmax / attention mask is read: additive (added to the logits, -inf = masked out) or
// boolean (nonzero = masked out, PyTorch's bool attn_mask / key_padding_mask convention).
enum class MaskKind { additive, boolean };

// softmax over the last dim of x [..., n]. mask (optional) [..., n] with a shape equal to a suffix
// of x's shape (broadcast over the leading dims), e.g. x [B, H, Lq, Lk] with mask [Lq, Lk].
// Rows that are fully masked give zeros (PyTorch: NaN).
Tensor softmax(const Tensor& x, Ctx& ctx, const Tensor* mask = nullptr, MaskKind kind = MaskKind::additive);

}  // namespace p3d
