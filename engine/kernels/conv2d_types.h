#pragma once
// The conv kernels' shared types: geometry, call shape, packed weights, and the K-block rule
// every direct path follows. The dispatcher (conv2d.h) and each variant (conv2d_phased.h,
// conv2d_small.h, winograd.h) include this, never each other's headers.
#include <cstdint>

#include "engine/arena.h"
#include "engine/kernels/act.h"
#include "engine/kernels/gemm.h"
#include "engine/pack_options.h"
#include "engine/tensor.h"

namespace p3d {


struct Conv2dGeom {  // everything fixed at load
    int cin = 0, cout = 0, kh = 1, kw = 1, sh = 1, sw = 1, ph = 0, pw = 0, dh = 1, dw = 1, groups = 1;
};
struct Conv2dShape {  // geometry plus the input size of one call
    Conv2dGeom g;
    int n = 1, h = 0, w = 0;
    int oh() const { return (h + 2 * g.ph - g.dh * (g.kh - 1) - 1) / g.sh + 1; }
    int ow() const { return (w + 2 * g.pw - g.dw * (g.kw - 1) - 1) / g.sw + 1; }
};

// When Winograd is used for a qualifying geometry (stride 1, 3x3, dilation 1, groups 1).
enum class WinoMode { auto_, never, always };

// Weights in the layout(s) the fast kernels want; built once by conv2d_pack.
struct PackedConv {
    Conv2dGeom g;
    KernelIsa isa = KernelIsa::scalar;  // micro-kernel family `packed` is laid out for
    WinoMode wino_mode = WinoMode::auto_;
    WinoWeights store = WinoWeights::both;
    bool wino_ok = false;  // Winograd may run: the geometry qualifies (and its channels pay, in auto_)
    Tensor packed;  // [groups][ceil(cout_g/MR)][cin_g*kh*kw][MR], zero-padded rows (undefined when
                    // store == stored and Winograd is possible: then it always runs Winograd)
    int wino_tile = 4;  // Winograd output tile: F(4x4, 3x3) or F(6x6, 3x3) (winograd_choose_tile)
    // bf16 (conv2d_pack with Precision::bf16, on convs that never take Winograd): `packed` holds
    // [groups][ceil(cout_g/14)][14 rows][ceil(K/2)] bf16 pairs (gemm_bf16.h), and every call runs
    // the bf16 implicit GEMM (conv2d.cpp conv_implicit_gemm_bf16).
    bool bf16 = false;
    Tensor wino;    // U = G g G^T [(tile+2)^2][ceil(cout/MR)][cin][MR] (store == stored / both), else undefined
};
// K-block length of the direct paths for this call (longer where B is read in place: plain 1x1
// and phased convs). Every direct path of one shape uses it, so they sum in the same order.
int conv2d_kblock(const Conv2dShape& s);

}  // namespace p3d
