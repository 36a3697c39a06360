#include "pro3d/models/data/mat_f32.h"

#include <cmath>
#include <utility>

#include "engine/check.h"

namespace p3d {

Mat4 mat4_round_f32(const Mat4& a) {
    Mat4 r;
    for (int i = 0; i < 16; ++i) r[i] = (double)(float)a[i];
    return r;
}

Mat4 mat4_inverse_f32_torch(const Mat4& a) {
    constexpr int n = 4;
    // m = A^T (the row-major A seen as a column-major matrix by LAPACK), row-major m[i][j]
    float m[n][n];
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) m[i][j] = (float)a[j * n + i];
    int ipiv[n];
    for (int k = 0; k < n; ++k) {  // sgetrf
        int p = k;
        for (int i = k + 1; i < n; ++i)
            if (std::fabs(m[i][k]) > std::fabs(m[p][k])) p = i;
        ipiv[k] = p;
        if (m[p][k] == 0.f) throw ShapeError("mat4_inverse_f32_torch: singular matrix");
        if (p != k)
            for (int j = 0; j < n; ++j) std::swap(m[k][j], m[p][j]);
        const float r = 1.f / m[k][k];
        for (int i = k + 1; i < n; ++i) m[i][k] = m[i][k] * r;
        for (int i = k + 1; i < n; ++i)
            for (int j = k + 1; j < n; ++j) {
                const float prod = m[i][k] * m[k][j];
                m[i][j] = m[i][j] - prod;
            }
    }
    Mat4 out{};
    for (int c = 0; c < n; ++c) {  // sgetrs('T') on column c of the identity
        float b[n];
        for (int i = 0; i < n; ++i) b[i] = i == c ? 1.f : 0.f;
        for (int i = 0; i < n; ++i) {  // U^T y = b (strsm left, upper, transposed, non-unit)
            float t = b[i];
            for (int k = 0; k < i; ++k) {
                const float prod = m[k][i] * b[k];
                t = t - prod;
            }
            b[i] = t / m[i][i];
        }
        for (int i = n - 1; i >= 0; --i) {  // L^T x = y (unit diagonal)
            float t = b[i];
            for (int k = i + 1; k < n; ++k) {
                const float prod = m[k][i] * b[k];
                t = t - prod;
            }
            b[i] = t;
        }
        for (int k = n - 1; k >= 0; --k)  // P^T: the interchanges in reverse order
            if (ipiv[k] != k) std::swap(b[k], b[ipiv[k]]);
        for (int i = 0; i < n; ++i) out[i * n + c] = (double)b[i];
    }
    return out;
}

}  // namespace p3d
