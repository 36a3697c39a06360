#pragma once
// Small fixed-size matrix helpers for the camera and BEV geometry: double, row-major.
#include <array>

namespace p3d {

using Mat3 = std::array<double, 9>;   // row-major 3x3
using Mat4 = std::array<double, 16>;  // row-major 4x4
using Vec3 = std::array<double, 3>;

Mat3 mat3_identity();
Mat4 mat4_identity();
Mat3 mat3_mul(const Mat3& a, const Mat3& b);
Mat4 mat4_mul(const Mat4& a, const Mat4& b);
Mat3 mat3_transpose(const Mat3& a);
double mat3_det(const Mat3& a);
// Inverses throw ShapeError on a singular matrix (callers validate user input before).
Mat3 mat3_inverse(const Mat3& a);
Mat4 mat4_inverse(const Mat4& a);
Vec3 mat3_apply(const Mat3& a, const Vec3& v);
Vec3 mat4_apply_point(const Mat4& a, const Vec3& p);  // a * [p; 1], first 3 rows
Mat4 mat4_from_rt(const Mat3& r, const Vec3& t);      // [r t; 0 0 0 1]
Mat3 mat4_rotation(const Mat4& a);                    // upper-left 3x3
Vec3 vec3_cross(const Vec3& a, const Vec3& b);
double vec3_dot(const Vec3& a, const Vec3& b);
double vec3_norm(const Vec3& a);

// Rodrigues rotation that maps unit vector `from` onto unit vector `to` (axis from x to).
Mat3 rotation_between(const Vec3& from, const Vec3& to);

}  // namespace p3d
