// One SynRoad frame: background copy, dynamic shadows, z-buffered objects with an id buffer,
// silhouette counts for truncation/occlusion, DAIR labels, then blur and noise.
#include "pro3d/tools/synth/frame.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "pro3d/tools/synth/shapes.h"

#pragma GCC optimize("fp-contract=off")  // same bytes for any -march (docs/synroad.md)

namespace p3d::synth {

namespace {

constexpr double kPi = 3.14159265358979323846;

double wrap(double a) {
    while (a > kPi) a -= 2 * kPi;
    while (a <= -kPi) a += 2 * kPi;
    return a;
}

template <class F>
void raster_mesh(const SynCam& cam, const Mesh& m, int rx0, int ry0, int rx1, int ry1, F&& frag) {
    for (const Tri& t : m) {
        V3 pc[3] = {cam.to_cam(t.p[0]), cam.to_cam(t.p[1]), cam.to_cam(t.p[2])};
        SV sv[2][3];
        int n = clip_project(cam, pc, t.u, t.v, sv);
        for (int k = 0; k < n; ++k)
            raster_tri(sv[k][0], sv[k][1], sv[k][2], rx0, ry0, rx1, ry1,
                       [&](int px, int py, float z, float u, float v) { frag(t, px, py, z, u, v); });
    }
}

}  // namespace

int occlusion_state(long visible, long in_image) {
    if (in_image <= 0) return 2;
    double occ = 1.0 - (double)visible / (double)in_image;
    return occ <= 0.05 ? 0 : occ <= 0.5 ? 1 : 2;
}

int truncation_state(const ObjectStats& s) {
    if (s.in_image >= s.total) return 0;
    return s.out_left_right ? 1 : 2;
}

ObjectStats silhouette_stats(const CameraScene& S, const DynObject& o, FrameBuffers& fb) {
    const SynCam& cam = S.cam;
    ObjectStats st;
    // Projected box bounds; the silhouette is inside them (all corners are in front).
    double u0 = 1e30, v0 = 1e30, u1 = -1e30, v1 = -1e30;
    for (const V3& p : box_corners(o)) {
        V3 c = cam.to_cam(p);
        double u = cam.fx * c.x / c.z + cam.cx, v = cam.fy * c.y / c.z + cam.cy;
        u0 = std::min(u0, u), u1 = std::max(u1, u), v0 = std::min(v0, v), v1 = std::max(v1, v);
    }
    int x0 = (int)std::floor(std::max(u0, -2.0 * cam.W)) - 1, x1 = (int)std::ceil(std::min(u1, 3.0 * cam.W)) + 1;
    int y0 = (int)std::floor(std::max(v0, -2.0 * cam.H)) - 1, y1 = (int)std::ceil(std::min(v1, 3.0 * cam.H)) + 1;
    int w = x1 - x0, h = y1 - y0;
    if (w <= 0 || h <= 0) return st;
    fb.mask.assign((size_t)w * h, 0);
    raster_mesh(cam, o.mesh, x0, y0, x1, y1, [&](const Tri&, int px, int py, float, float, float) {
        fb.mask[(size_t)(py - y0) * w + (px - x0)] = 1;
    });
    int bx0 = cam.W, by0 = cam.H, bx1 = -1, by1 = -1;
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
            if (!fb.mask[(size_t)y * w + x]) continue;
            st.total++;
            int px = x + x0, py = y + y0;
            bool in_x = px >= 0 && px < cam.W, in_y = py >= 0 && py < cam.H;
            if (in_x && in_y) {
                st.in_image++;
                bx0 = std::min(bx0, px), bx1 = std::max(bx1, px), by0 = std::min(by0, py), by1 = std::max(by1, py);
            } else if (!in_x) {
                st.out_left_right = true;
            } else {
                st.out_top_bottom = true;
            }
        }
    if (st.in_image > 0) {
        st.bbox[0] = bx0, st.bbox[1] = by0, st.bbox[2] = bx1 + 1, st.bbox[3] = by1 + 1;
    }
    return st;
}

FrameRender render_frame(const CameraScene& S, uint64_t frame_seed, bool night, FrameBuffers& fb) {
    Rng rng(frame_seed);
    return render_objects(S, sample_objects(S, rng), night, fb);
}

FrameRender render_objects(const CameraScene& S, std::vector<DynObject> objects, bool night, FrameBuffers& fb) {
    const SynCam& cam = S.cam;
    const int W = cam.W, H = cam.H;
    const size_t npx = (size_t)W * H;
    FrameRender fr;
    fr.night = night;
    fr.objects = std::move(objects);
    const Lighting& L = night ? S.night : S.day;
    fb.bgr.resize(npx * 3);
    fb.depth.resize(npx);
    fb.id.resize(npx);
    fb.shadow.resize(npx);
    std::memcpy(fb.bgr.data(), night ? S.bg_night.data() : S.bg_day.data(), npx * 3);
    std::memcpy(fb.depth.data(), S.bg_depth.data(), npx * sizeof(float));
    std::memset(fb.id.data(), 0, npx * sizeof(uint16_t));
    // Day: soft ground shadows of the dynamic objects (box corners cast along the sun).
    if (!night) {
        std::memset(fb.shadow.data(), 0, npx);
        const V3 s = S.day.sun;
        for (const DynObject& o : fr.objects) {
            std::vector<std::array<double, 2>> pts;
            for (const V3& p : box_corners(o)) {
                double k = p.z / s.z;
                pts.push_back({p.x - s.x * k, p.y - s.y * k});
            }
            std::vector<double> hull = convex_hull(pts);
            size_t n = hull.size() / 2;
            Mesh poly;
            for (size_t i = 1; i + 1 < n; ++i) {
                Tri t;
                t.p[0] = {hull[0], hull[1], 0.02};
                t.p[1] = {hull[2 * i], hull[2 * i + 1], 0.02};
                t.p[2] = {hull[2 * i + 2], hull[2 * i + 3], 0.02};
                poly.push_back(t);
            }
            raster_mesh(cam, poly, 0, 0, W, H, [&](const Tri&, int px, int py, float z, float, float) {
                size_t o2 = (size_t)py * W + px;
                if (S.bg_ground[o2] && z <= fb.depth[o2] * 1.002f + 0.05f) fb.shadow[o2] = 1;
            });
        }
        for (size_t i = 0; i < npx; ++i)
            if (fb.shadow[i])
                for (int c = 0; c < 3; ++c) fb.bgr[i * 3 + c] = (uint8_t)((fb.bgr[i * 3 + c] * 150 + 128) >> 8);
    }
    // Objects, z-buffered against the background and each other.
    for (size_t k = 0; k < fr.objects.size(); ++k) {
        const uint16_t oid = (uint16_t)(k + 1);
        for (const Tri& t : fr.objects[k].mesh) {
            V3 pc[3] = {cam.to_cam(t.p[0]), cam.to_cam(t.p[1]), cam.to_cam(t.p[2])};
            SV sv[2][3];
            int n = clip_project(cam, pc, t.u, t.v, sv);
            if (!n) continue;
            float base[3];
            shade_base(t, L, cam, base);
            for (int q = 0; q < n; ++q)
                raster_tri(sv[q][0], sv[q][1], sv[q][2], 0, 0, W, H, [&](int px, int py, float z, float u, float v) {
                    size_t o2 = (size_t)py * W + px;
                    if (!(z < fb.depth[o2])) return;
                    fb.depth[o2] = z;
                    fb.id[o2] = oid;
                    shade_pixel(t, base, u, v, night, &fb.bgr[o2 * 3]);
                });
        }
    }
    // Measurement: silhouettes alone, visible pixels from the id buffer.
    fr.stats.resize(fr.objects.size());
    for (size_t k = 0; k < fr.objects.size(); ++k) fr.stats[k] = silhouette_stats(S, fr.objects[k], fb);
    for (size_t i = 0; i < npx; ++i)
        if (fb.id[i]) fr.stats[fb.id[i] - 1].visible++;
    Lidar2Cam l2c;
    for (int i = 0; i < 9; ++i) l2c.r[i] = cam.R[i];
    for (int i = 0; i < 3; ++i) l2c.t[i] = cam.t[i];
    for (size_t k = 0; k < fr.objects.size(); ++k) {
        const DynObject& o = fr.objects[k];
        const ObjectStats& st = fr.stats[k];
        if (st.visible < kMinVisible) continue;
        DairObject d;
        d.type = o.type;
        d.truncated_state = truncation_state(st);
        d.occluded_state = occlusion_state(st.visible, st.in_image);
        d.box2d = {(double)st.bbox[0], (double)st.bbox[1], (double)st.bbox[2], (double)st.bbox[3]};
        d.h = o.h, d.w = o.w, d.l = o.l;
        d.x = o.x, d.y = o.y, d.z = o.h / 2;
        d.rotation = wrap(o.yaw);
        d.alpha = dair_alpha(d.rotation, l2c, l2c.apply({o.x, o.y, 0.0}));
        fr.labels.push_back(d);
        fr.label_object.push_back((int)k);
    }
    return fr;
}

void sensor_effects(const CameraScene& S, uint64_t seed, bool night, FrameBuffers& fb) {
    const int W = S.cam.W, H = S.cam.H;
    Rng rng(seed ^ 0xABCDEF12345ull);
    // Separable [a, 256 - 2a, a] / 256 blur (defocus / motion), integer arithmetic.
    int a = (int)rng.range(20, 70);
    int b = 256 - 2 * a;
    fb.tmp.resize(fb.bgr.size());
    const int rs = W * 3;
    for (int y = 0; y < H; ++y) {
        const uint8_t* s = &fb.bgr[(size_t)y * rs];
        uint8_t* d = &fb.tmp[(size_t)y * rs];
        for (int x = 0; x < W; ++x) {
            int xl = x > 0 ? x - 1 : 0, xr = x + 1 < W ? x + 1 : W - 1;
            for (int c = 0; c < 3; ++c) d[x * 3 + c] = (uint8_t)((a * s[xl * 3 + c] + b * s[x * 3 + c] + a * s[xr * 3 + c] + 128) >> 8);
        }
    }
    // Vertical pass plus noise: Gaussian-like (sum of 4 bytes) luminance + chroma noise.
    const double sd = night ? rng.range(4.0, 7.0) : rng.range(1.5, 3.5);
    const int k = (int)std::lround(sd * 256.0 / 147.8);
    const uint64_t nseed = rng.next();
    for (int y = 0; y < H; ++y) {
        const uint8_t* up = &fb.tmp[(size_t)(y > 0 ? y - 1 : 0) * rs];
        const uint8_t* mid = &fb.tmp[(size_t)y * rs];
        const uint8_t* dn = &fb.tmp[(size_t)(y + 1 < H ? y + 1 : H - 1) * rs];
        uint8_t* d = &fb.bgr[(size_t)y * rs];
        for (int x = 0; x < W; ++x) {
            uint64_t r = splitmix64(nseed + (uint64_t)y * W + x);
            int lum = (int)((r & 0xFF) + ((r >> 8) & 0xFF) + ((r >> 16) & 0xFF) + ((r >> 24) & 0xFF)) - 510;
            for (int c = 0; c < 3; ++c) {
                int chroma = (int)((r >> (32 + 8 * c)) & 0xFF) - 128;
                int v = (a * up[x * 3 + c] + b * mid[x * 3 + c] + a * dn[x * 3 + c] + 128) >> 8;
                v += (lum * k + chroma * k / 3) / 256;
                d[x * 3 + c] = (uint8_t)std::clamp(v, 0, 255);
            }
        }
    }
}

}  // namespace p3d::synth
