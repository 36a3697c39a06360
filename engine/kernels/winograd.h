#pragma once
// Winograd F(4x4, 3x3) and F(6x6, 3x3) convolution for stride-1, ungrouped 3x3 convs (any
// padding, any dilation equal in both axes: each output phase is an undilated conv over input
// samples D apart).
//   Y = A^T [ sum_ci (G g G^T) .* (B^T d B) ] A  per NxN input tile d -> TMxTM output tile
// (N = TM + 2), as N^2 GEMMs M[xi][co, tile] = U[xi][co, ci] x V[xi][ci, tile] on the shared
// micro-kernel. The tile is fixed per conv at pack time (PackedConv::wino_tile).
// Not bit-exact with the direct sum (different arithmetic): see docs/perf.md for its error.
#include "engine/kernels/conv2d_types.h"

namespace p3d {

bool winograd_qualifies(const Conv2dGeom& g);
// Whether Winograd is expected to beat the implicit GEMM for this call (by measured shapes).
bool winograd_pays(const Conv2dShape& s, int tile);
// The output tile for a qualifying geometry: 6 (F(6x6, 3x3)) or 4 (F(4x4, 3x3)).
int winograd_choose_tile(const Conv2dGeom& g);
// The channel part of winograd_pays: conv2d_pack only builds Winograd weights (4x the size) then.
bool winograd_pays_channels(const Conv2dGeom& g);
// U = G g G^T for every (co, ci), as micro-kernel A panels [N^2][ceil(cout/MR)][cin][MR], computed
// in float from the direct panels w.packed (so stored and per-call U are bit-identical).
int64_t winograd_u_floats(const PackedConv& w);
void winograd_build_u(const PackedConv& w, float* u);  // parallel over panels
Tensor winograd_pack(const PackedConv& w);               // a heap Tensor holding winograd_build_u
// y = act(conv(x, w) + bias + residual) with the U panels `u` of w.wino_tile (w.packed unused).
void conv2d_winograd(const Conv2dShape& s, const float* x, const PackedConv& w, const float* u, const float* bias,
                     const float* residual, Act act, float* y, Arena& scratch);

}  // namespace p3d
