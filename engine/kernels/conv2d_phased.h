#pragma once
// Direct convolution with B read in place from a phase-split, zero-padded copy of the input (no
// im2col packing): for stride (sh, sw) the padded input xp is split into phase planes
//   Q[ci][a][c][s][q] = xp[ci][s*sh + a][q*sw + c],
// so that for k = (ci, ki, kj) and widened output column n' = oh*Wq + ow
//   B[k, n'] = xp[ci][oh*sh + ki*dh][ow*sw + kj*dw] = Q[ci][(ki*dh)%sh][(kj*dw)%sw][oh + (ki*dh)/sh][ow + (kj*dw)/sw]
//            = Q_base + off[k] + n',
// a fixed per-k offset: the micro-kernel reads B rows straight from Q (BMode::offsets). Where
// rounding each output row up to whole micro-panels wastes little, the kernel computes panels per
// output row and writes y directly with its fused epilogue. Otherwise the output is computed on
// the widened grid OH x Wq (Wq = OW + (kw-1)*dw/sw; the extra columns are discarded) into
// per-thread scratch, then bias, residual and activation are applied on the copy to y. Same k order, same K-blocks and same epilogue arithmetic as the implicit GEMM: the result
// is bit-identical to conv2d_implicit_gemm_f32.
#include "engine/kernels/conv2d_types.h"

namespace p3d {

// Whether conv2d_nchw_f32 runs this (non-Winograd) conv on the phased path: not the plain 1x1
// stride-1 conv (read in place already); the widened grid wastes <= 1/8; and the cost rule in
// conv2d_phased.cpp (stride 1 up to 32 MB of phase copy; strided: the stem, small wide 1x1s).
bool conv2d_phased_applies(const Conv2dShape& s);
// Scratch bytes of the phase copy (-1: stride too large for the phase table).
int64_t conv2d_phased_bytes(const Conv2dShape& s);

// Whether conv2d_phased_f32 may write y over its own residual (y == residual) for weights
// packed for `isa`.
bool conv2d_phased_in_place_ok(const Conv2dShape& s, KernelIsa isa);

void conv2d_phased_f32(const Conv2dShape& s, const float* x, const PackedConv& w, const float* bias,
                       const float* residual, Act act, float* y, Arena& scratch);

}  // namespace p3d
