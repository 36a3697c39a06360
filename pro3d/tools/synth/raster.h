#pragma once
// Minimal triangle rasteriser for SynRoad: world triangles (virtual-LiDAR frame) are moved to the
// camera, clipped at the near plane, projected with K and scanned with edge functions at pixel
// centres; depth = camera z via perspective-correct 1/z, with perspective-correct (u, v) for
// procedural textures. The fragment callback does depth test, id and colour writes.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

// Same rounding for any -march: no fused multiply-add in SynRoad code (docs/synroad.md).
#pragma GCC push_options
#pragma GCC optimize("fp-contract=off")

namespace p3d::synth {

struct V3 {
    double x = 0, y = 0, z = 0;
};
inline V3 operator+(V3 a, V3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline V3 operator-(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline V3 operator*(V3 a, double s) { return {a.x * s, a.y * s, a.z * s}; }
inline double dot(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline V3 cross(V3 a, V3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
inline double norm(V3 a) { return std::sqrt(dot(a, a)); }
inline V3 normalized(V3 a) {
    double n = norm(a);
    return n > 0 ? a * (1.0 / n) : a;
}

// Texture kinds understood by the shader.
enum Tex : uint8_t { kTexPlain = 0, kTexFacade = 1, kTexGlass = 2, kTexBark = 3, kTexLeaves = 4, kTexCloth = 5 };

// One triangle of a mesh. (u, v) are surface coordinates in metres (textures).
struct Tri {
    V3 p[3];
    float u[3] = {0, 0, 0}, v[3] = {0, 0, 0};
    float rgb[3] = {128, 128, 128};  // base colour 0..255
    V3 n;                            // outward unit normal (shading)
    uint8_t tex = kTexPlain;
    bool emissive = false;  // lights: colour is not shaded
    uint32_t seed = 0;      // texture variation
};
using Mesh = std::vector<Tri>;

// Pinhole camera with its virtual-LiDAR -> camera pose (X_cam = R X + t).
struct SynCam {
    int W = 0, H = 0;
    double fx = 0, fy = 0, cx = 0, cy = 0;
    double R[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    double t[3] = {0, 0, 0};
    V3 pos;  // camera centre in the LiDAR frame
    V3 to_cam(V3 p) const {
        return {R[0] * p.x + R[1] * p.y + R[2] * p.z + t[0], R[3] * p.x + R[4] * p.y + R[5] * p.z + t[1],
                R[6] * p.x + R[7] * p.y + R[8] * p.z + t[2]};
    }
    // LiDAR-frame direction of the ray through pixel (px, py).
    V3 ray(double px, double py) const {
        V3 c{(px - cx) / fx, (py - cy) / fy, 1.0};
        return {R[0] * c.x + R[3] * c.y + R[6] * c.z, R[1] * c.x + R[4] * c.y + R[7] * c.z,
                R[2] * c.x + R[5] * c.y + R[8] * c.z};
    }
};

// Screen vertex: pixel position, 1/z, u/z, v/z.
struct SV {
    float x, y, iz, uz, vz;
};

constexpr double kNear = 0.05;

// Near-plane clipping and projection of one camera-space triangle; writes 0..2 screen triangles.
inline int clip_project(const SynCam& cam, const V3 pc[3], const float* u, const float* v, SV out[2][3]) {
    struct CV {
        V3 p;
        float u, v;
    };
    CV in[3] = {{pc[0], u[0], v[0]}, {pc[1], u[1], v[1]}, {pc[2], u[2], v[2]}};
    CV poly[4];
    int n = 0;
    for (int i = 0; i < 3; ++i) {
        const CV& s = in[i];
        const CV& e = in[(i + 1) % 3];
        bool si = s.p.z >= kNear, ei = e.p.z >= kNear;
        if (si) poly[n++] = s;
        if (si != ei) {
            double k = (kNear - s.p.z) / (e.p.z - s.p.z);
            poly[n++] = {s.p + (e.p - s.p) * k, (float)(s.u + k * (e.u - s.u)), (float)(s.v + k * (e.v - s.v))};
        }
    }
    if (n < 3) return 0;
    SV sv[4];
    for (int i = 0; i < n; ++i) {
        double iz = 1.0 / poly[i].p.z;
        double x = cam.fx * poly[i].p.x * iz + cam.cx, y = cam.fy * poly[i].p.y * iz + cam.cy;
        x = std::clamp(x, -1e6, 1e6);
        y = std::clamp(y, -1e6, 1e6);
        sv[i] = {(float)x, (float)y, (float)iz, (float)(poly[i].u * iz), (float)(poly[i].v * iz)};
    }
    out[0][0] = sv[0], out[0][1] = sv[1], out[0][2] = sv[2];
    if (n == 4) {
        out[1][0] = sv[0], out[1][1] = sv[2], out[1][2] = sv[3];
        return 2;
    }
    return 1;
}

// Calls frag(px, py, z, u, v) for every pixel centre inside the triangle and the rectangle
// [rx0, rx1) x [ry0, ry1).
template <class F>
inline void raster_tri(const SV& a, const SV& b, const SV& c, int rx0, int ry0, int rx1, int ry1, F&& frag) {
    float area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
    if (!(std::fabs(area) > 1e-9f)) return;
    float inv = 1.0f / area;
    int x0 = std::max(rx0, (int)std::floor(std::min({a.x, b.x, c.x}) - 0.5f));
    int x1 = std::min(rx1 - 1, (int)std::ceil(std::max({a.x, b.x, c.x}) - 0.5f));
    int y0 = std::max(ry0, (int)std::floor(std::min({a.y, b.y, c.y}) - 0.5f));
    int y1 = std::min(ry1 - 1, (int)std::ceil(std::max({a.y, b.y, c.y}) - 0.5f));
    if (x0 > x1 || y0 > y1) return;
    // w_a(p) = ((b - p) x (c - p)) / area, linear in p: w = A*px + B*py + C.
    float Aa = (b.y - c.y) * inv, Ba = (c.x - b.x) * inv, Ca = (b.x * c.y - b.y * c.x) * inv;
    float Ab = (c.y - a.y) * inv, Bb = (a.x - c.x) * inv, Cb = (c.x * a.y - c.y * a.x) * inv;
    float Ac = (a.y - b.y) * inv, Bc = (b.x - a.x) * inv, Cc = (a.x * b.y - a.y * b.x) * inv;
    for (int py = y0; py <= y1; ++py) {
        float fy = py + 0.5f;
        for (int px = x0; px <= x1; ++px) {
            float fx = px + 0.5f;
            float wa = Aa * fx + Ba * fy + Ca, wb = Ab * fx + Bb * fy + Cb, wc = Ac * fx + Bc * fy + Cc;
            if (wa < 0 || wb < 0 || wc < 0) continue;
            float iz = wa * a.iz + wb * b.iz + wc * c.iz;
            if (!(iz > 0)) continue;
            float z = 1.0f / iz;
            float u = (wa * a.uz + wb * b.uz + wc * c.uz) * z;
            float v = (wa * a.vz + wb * b.vz + wc * c.vz) * z;
            frag(px, py, z, u, v);
        }
    }
}

}  // namespace p3d::synth

#pragma GCC pop_options
