#include "pro3d/models/data/mat.h"

#include <algorithm>
#include <cmath>

#include "engine/check.h"

namespace p3d {

Mat3 mat3_identity() { return {1, 0, 0, 0, 1, 0, 0, 0, 1}; }
Mat4 mat4_identity() { return {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}; }

Mat3 mat3_mul(const Mat3& a, const Mat3& b) {
    Mat3 c{};
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            for (int k = 0; k < 3; ++k) c[i * 3 + j] += a[i * 3 + k] * b[k * 3 + j];
    return c;
}
Mat4 mat4_mul(const Mat4& a, const Mat4& b) {
    Mat4 c{};
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j)
            for (int k = 0; k < 4; ++k) c[i * 4 + j] += a[i * 4 + k] * b[k * 4 + j];
    return c;
}
Mat3 mat3_transpose(const Mat3& a) {
    Mat3 t{};
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) t[j * 3 + i] = a[i * 3 + j];
    return t;
}
double mat3_det(const Mat3& a) {
    return a[0] * (a[4] * a[8] - a[5] * a[7]) - a[1] * (a[3] * a[8] - a[5] * a[6]) +
           a[2] * (a[3] * a[7] - a[4] * a[6]);
}
Mat3 mat3_inverse(const Mat3& a) {
    double det = mat3_det(a);
    P3D_CHECK(std::isfinite(det) && det != 0.0, "singular 3x3 matrix");
    Mat3 r;
    r[0] = (a[4] * a[8] - a[5] * a[7]) / det;
    r[1] = (a[2] * a[7] - a[1] * a[8]) / det;
    r[2] = (a[1] * a[5] - a[2] * a[4]) / det;
    r[3] = (a[5] * a[6] - a[3] * a[8]) / det;
    r[4] = (a[0] * a[8] - a[2] * a[6]) / det;
    r[5] = (a[2] * a[3] - a[0] * a[5]) / det;
    r[6] = (a[3] * a[7] - a[4] * a[6]) / det;
    r[7] = (a[1] * a[6] - a[0] * a[7]) / det;
    r[8] = (a[0] * a[4] - a[1] * a[3]) / det;
    return r;
}
Mat4 mat4_inverse(const Mat4& m) {
    // Gauss-Jordan with partial pivoting (double).
    double a[4][8];
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 8; ++j) a[i][j] = j < 4 ? m[i * 4 + j] : (j - 4 == i ? 1.0 : 0.0);
    for (int c = 0; c < 4; ++c) {
        int p = c;
        for (int r = c + 1; r < 4; ++r)
            if (std::fabs(a[r][c]) > std::fabs(a[p][c])) p = r;
        P3D_CHECK(std::isfinite(a[p][c]) && std::fabs(a[p][c]) > 1e-300, "singular 4x4 matrix");
        if (p != c)
            for (int j = 0; j < 8; ++j) std::swap(a[p][j], a[c][j]);
        double inv = 1.0 / a[c][c];
        for (int j = 0; j < 8; ++j) a[c][j] *= inv;
        for (int r = 0; r < 4; ++r) {
            if (r == c) continue;
            double f = a[r][c];
            if (f != 0.0)
                for (int j = 0; j < 8; ++j) a[r][j] -= f * a[c][j];
        }
    }
    Mat4 r;
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) r[i * 4 + j] = a[i][4 + j];
    return r;
}
Vec3 mat3_apply(const Mat3& a, const Vec3& v) {
    return {a[0] * v[0] + a[1] * v[1] + a[2] * v[2], a[3] * v[0] + a[4] * v[1] + a[5] * v[2],
            a[6] * v[0] + a[7] * v[1] + a[8] * v[2]};
}
Vec3 mat4_apply_point(const Mat4& a, const Vec3& p) {
    return {a[0] * p[0] + a[1] * p[1] + a[2] * p[2] + a[3], a[4] * p[0] + a[5] * p[1] + a[6] * p[2] + a[7],
            a[8] * p[0] + a[9] * p[1] + a[10] * p[2] + a[11]};
}
Mat4 mat4_from_rt(const Mat3& r, const Vec3& t) {
    return {r[0], r[1], r[2], t[0], r[3], r[4], r[5], t[1], r[6], r[7], r[8], t[2], 0, 0, 0, 1};
}
Mat3 mat4_rotation(const Mat4& a) { return {a[0], a[1], a[2], a[4], a[5], a[6], a[8], a[9], a[10]}; }

Vec3 vec3_cross(const Vec3& a, const Vec3& b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double vec3_dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
double vec3_norm(const Vec3& a) { return std::sqrt(vec3_dot(a, a)); }

Mat3 rotation_between(const Vec3& from, const Vec3& to) {
    // BEVHeight get_sensor2virtual: axis = normalize(from x to), angle = acos(from . to), Rodrigues.
    Vec3 ax = vec3_cross(from, to);
    double s = vec3_norm(ax);
    double c = std::max(-1.0, std::min(1.0, vec3_dot(from, to)));
    // Degenerate (parallel vectors): the reference yields NaN there; identity is the limit.
    if (s < 1e-15) return mat3_identity();
    for (double& v : ax) v /= s;
    double th = std::acos(c), ct = std::cos(th), st = std::sin(th), vt = 1 - ct;
    const double x = ax[0], y = ax[1], z = ax[2];
    return {ct + x * x * vt,     x * y * vt - z * st, x * z * vt + y * st,
            y * x * vt + z * st, ct + y * y * vt,     y * z * vt - x * st,
            z * x * vt - y * st, z * y * vt + x * st, ct + z * z * vt};
}

}  // namespace p3d
