#pragma once
// The float32 4x4 inverse of the PyTorch reference: BEVHeight's dataset inverts sensor2ego with
// torch (float32) before it derives the ground plane (get_denorm), so the plane carries that
// inverse's rounding; the engine reproduces it bit for bit (docs/models.md "Engine vs reference").
#include "pro3d/models/data/mat.h"

namespace p3d {

// inv(A) as torch 1.13's CPU linalg.inv computes it for a float32 matrix: A rounded to float;
// LU of A^T with partial pivoting (LAPACK sgetrf: right-looking, first largest |pivot|, the
// column scaled by the pivot's reciprocal), then sgetrs('T') on the identity (U^T y = e_c, L^T x
// = y, interchanges undone in reverse); every operation rounded to float (no FMA). Returned as
// double (exact float values). Throws ShapeError on a zero pivot.
Mat4 mat4_inverse_f32_torch(const Mat4& a);

// Elementwise rounding to float (kept as double).
Mat4 mat4_round_f32(const Mat4& a);

}  // namespace p3d
