#pragma once
// BEVHeight's height-based geometry (docs/bevheight-io.md, "3. Geometry"): the frustum of
// (pixel, height-bin) points, their lifting through the ground plane into the ego frame, the
// 27-value camera vector of HeightNet's MLP, and voxel ids.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/tensor.h"
#include "pro3d/models/data/camera.h"

namespace p3d {

// The BEV grid and the frustum it is lifted from. Defaults: exps/dair-v2x r101_864_1536_256x256_102.
struct BevGridConfig {
    std::array<double, 3> x_bound{0.0, 102.4, 0.4};    // [lo, hi, step] metres, ego x
    std::array<double, 3> y_bound{-51.2, 51.2, 0.4};   // ego y
    std::array<double, 3> z_bound{-5.0, 3.0, 8.0};     // ego z (one cell: z only filters)
    std::array<double, 3> d_bound{-2.0, 0.0, 90.0};    // [dmin, dmax, D]: height bins
    int final_h = 864, final_w = 1536;                  // network input size (after ida)
    int downsample = 16;                                // image stride of the lifted features

    int fh() const { return final_h / downsample; }
    int fw() const { return final_w / downsample; }
    int depth() const { return (int)d_bound[2]; }
    // voxel_num = LongTensor((hi - lo) / step): truncation of the double quotient
    int nx() const { return (int)((x_bound[1] - x_bound[0]) / x_bound[2]); }
    int ny() const { return (int)((y_bound[1] - y_bound[0]) / y_bound[2]); }
    int nz() const { return (int)((z_bound[1] - z_bound[0]) / z_bound[2]); }

    // Keys (all optional, defaults above): x_bound, y_bound, z_bound, d_bound (3 numbers each),
    // final_dim [H, W], downsample_factor. Validated; errors name `where`.
    static BevGridConfig from_json(const nlohmann::json& j, const std::string& where);
    nlohmann::json to_json() const;
    void validate(const std::string& where) const;  // throws InputError
};

// Height bins d_k = dmin + (dmax - dmin) * (k / D)^1.5, k = 0..D-1, in double, stored as float.
std::vector<float> height_bins(const BevGridConfig& g);
// torch.linspace(start, end, n) in float32, bit-exact with torch 1.13's CPU kernel (AVX2 build:
// 8-lane vector chunks, fused multiply-add in the scalar path and the chunk base). Other torch
// builds may differ by 1 ulp. out: [n].
void linspace_f32(float start, float end, int64_t n, float* out);
// The frustum buffer [D, fH, fW, 4] = (u', v', d_k, 1) (u' = linspace(0, final_w - 1, fW)).
Tensor create_frustum(const BevGridConfig& g);

// Ego-frame xyz of every frustum point for one camera: out [D, fH, fW, 3] (float32).
//   [u, v, d] = ida^-1 [u', v', d_k];  r = K^-1 [u, v, 1];  P_cam = (h_ref - d) r / (n_down . r)
//   P = bda * T_c2e * P_cam.  Rays parallel to the ground give non-finite points (dropped later).
// Computed in double from float32-rounded matrices; matches the float32 reference to ~1e-6 rel.
void compute_geometry(const CameraModel& cam, const Mat4& ida, const Mat4& bda, const BevGridConfig& g,
                      float* out_xyz);

// One point of the same mapping, in double without float32 rounding of the matrices: the
// augmented-image pixel (u', v') at height d above the reference plane -> ego xyz.
Vec3 lift_pixel(const CameraModel& cam, const Mat4& ida, const Mat4& bda, double u_aug, double v_aug, double d);

// HeightNet's 27-value camera vector (docs/bevheight-io.md, "3. Geometry"), float32:
//   fx fy cx cy | ida00 ida01 ida03 ida10 ida11 ida13 | bda00 bda01 bda10 bda11 bda22 | sensor2ego[:3,:4]
std::array<float, 27> camera_mlp_input(const CameraModel& cam, const Mat4& ida, const Mat4& bda);

// Voxel index of one ego point, BEVHeight's rule in float32:
//   idx = int((xyz - (voxel_coord - voxel_size / 2)) / voxel_size)   (truncation toward zero)
// Returns the flattened BEV cell y * nx + x, or -1 if the point is dropped (x, y, z index out of
// [0, n) or a non-finite coordinate).
struct VoxelIndexer {
    float lo[3];    // voxel_coord - voxel_size / 2, float32 as in the reference buffers
    float size[3];  // voxel_size (float32)
    int n[3];       // voxel_num
    explicit VoxelIndexer(const BevGridConfig& g);
    int32_t operator()(const float* xyz) const;
    void ids(const float* xyz, int64_t npts, int32_t* out_xyz3) const;  // raw (x, y, z) ints, [n, 3]
};

}  // namespace p3d
