// SynRoad camera scenes: pose sampling, road layout and ground materials, static clutter,
// lighting, and the empty background render (ground/sky 2x2 supersampled, clutter z-buffered).
#include "pro3d/tools/synth/scene.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "engine/parallel.h"
#include "pro3d/tools/synth/rng.h"
#include "pro3d/tools/synth/shapes.h"

#pragma GCC optimize("fp-contract=off")  // same bytes for any -march (docs/synroad.md)

namespace p3d::synth {

namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;

float vnoise(double x, double y, uint64_t seed) {
    double fx = std::floor(x), fy = std::floor(y);
    int64_t ix = (int64_t)fx, iy = (int64_t)fy;
    float tx = (float)(x - fx), ty = (float)(y - fy);
    tx = tx * tx * (3 - 2 * tx);
    ty = ty * ty * (3 - 2 * ty);
    float a = hash_unit(hash3(ix, iy, seed)), b = hash_unit(hash3(ix + 1, iy, seed));
    float c = hash_unit(hash3(ix, iy + 1, seed)), d = hash_unit(hash3(ix + 1, iy + 1, seed));
    return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty;
}
float fbm(double x, double y, uint64_t seed) {
    return 0.5f * vnoise(x, y, seed) + 0.3f * vnoise(2 * x, 2 * y, seed + 1) + 0.2f * vnoise(4 * x, 4 * y, seed + 2);
}
double fract(double v) { return v - std::floor(v); }

inline uint8_t clamp8(float v) { return (uint8_t)(v < 0 ? 0 : v > 255 ? 255 : (int)(v + 0.5f)); }

}  // namespace

bool RoadLayout::on_sidewalk(double x, double y) const {
    double ay = std::fabs(y - main_y);
    if (ay > main_hw() && ay <= main_hw() + walk_w && !on_cross(x, y)) return true;
    if (cross) {
        double ax = std::fabs(x - cross_x);
        if (ax > cross_hw() && ax <= cross_hw() + walk_w && !on_main(x, y)) return true;
    }
    return false;
}

std::vector<double> convex_hull(std::vector<std::array<double, 2>> p) {
    std::sort(p.begin(), p.end());
    p.erase(std::unique(p.begin(), p.end()), p.end());
    if (p.size() < 3) return {};
    std::vector<std::array<double, 2>> h(2 * p.size());
    size_t k = 0;
    auto cr = [](const std::array<double, 2>& o, const std::array<double, 2>& a, const std::array<double, 2>& b) {
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    };
    for (size_t i = 0; i < p.size(); ++i) {
        while (k >= 2 && cr(h[k - 2], h[k - 1], p[i]) <= 0) k--;
        h[k++] = p[i];
    }
    for (size_t i = p.size() - 1, t = k + 1; i > 0; --i) {
        while (k >= t && cr(h[k - 2], h[k - 1], p[i - 1]) <= 0) k--;
        h[k++] = p[i - 1];
    }
    std::vector<double> out;
    for (size_t i = 0; i + 1 < k; ++i) out.push_back(h[i][0]), out.push_back(h[i][1]);
    return out;
}

bool in_hull(const std::vector<double>& h, double x, double y) {
    size_t n = h.size() / 2;
    if (n < 3) return false;
    for (size_t i = 0; i < n; ++i) {
        size_t j = (i + 1) % n;
        double c = (h[2 * j] - h[2 * i]) * (y - h[2 * i + 1]) - (h[2 * j + 1] - h[2 * i + 1]) * (x - h[2 * i]);
        if (c < 0) return false;
    }
    return true;
}

void shade_base(const Tri& t, const Lighting& L, const SynCam& cam, float out[3]) {
    V3 c = (t.p[0] + t.p[1] + t.p[2]) * (1.0 / 3);
    float k[3];
    if (t.emissive) {
        for (int i = 0; i < 3; ++i) out[i] = t.rgb[i] * (L.night ? 1.0f : 0.72f);
        return;
    }
    if (!L.night) {
        double sd = std::max(0.0, dot(t.n, L.sun));
        float sky = (float)(0.8 + 0.2 * t.n.z);
        for (int i = 0; i < 3; ++i) k[i] = L.ambient[i] * sky + L.sun_rgb[i] * (float)sd;
    } else {
        for (int i = 0; i < 3; ++i) k[i] = L.ambient[i];
        for (const Light& l : L.lights) {
            V3 d = l.pos - c;
            double dist = norm(d);
            double f = std::max(0.0, dot(t.n, d * (1.0 / (dist + 1e-9)))) / (1.0 + (dist * dist) / (l.radius * l.radius));
            for (int i = 0; i < 3; ++i) k[i] += (float)(1.6 * f) * l.rgb[i] / 255.0f;
        }
    }
    double dist = norm(c - cam.pos);
    float h = (float)(1.0 - std::exp(-dist / (L.night ? 250.0 : 550.0)));
    for (int i = 0; i < 3; ++i) out[i] = (t.rgb[i] * k[i]) * (1 - h) + L.haze[i] * h;
}

void shade_pixel(const Tri& t, const float base[3], float u, float v, bool night, uint8_t* bgr) {
    float m = 1.0f;
    float rgb[3] = {base[0], base[1], base[2]};
    switch (t.tex) {
        case kTexPlain:
            m = 0.95f + 0.10f * hash_unit(hash3((int64_t)std::floor(u * 12), (int64_t)std::floor(v * 12), t.seed));
            break;
        case kTexFacade: {
            double fu = fract(u / 3.2), fv = fract(v / 3.3);
            int64_t cu = (int64_t)std::floor(u / 3.2), cv = (int64_t)std::floor(v / 3.3);
            if (fu > 0.22 && fu < 0.78 && fv > 0.28 && fv < 0.8 && v > 1.0) {
                float lit = hash_unit(hash3(cu, cv, t.seed + 7));
                if (night) {
                    if (lit < 0.35f) {
                        rgb[0] = 235, rgb[1] = 205, rgb[2] = 140;
                    } else {
                        rgb[0] = 12, rgb[1] = 13, rgb[2] = 18;
                    }
                } else {
                    float r = 0.75f + 0.5f * lit;
                    rgb[0] = 55 * r, rgb[1] = 68 * r, rgb[2] = 82 * r;
                }
                m = 1.0f;
            } else {
                m = 0.93f + 0.14f * vnoise(u * 4, v * 4, t.seed);
            }
            break;
        }
        case kTexGlass:
            m = 0.8f + 0.45f * (float)std::clamp(fract(v * 0.8 + u * 0.15), 0.0, 1.0);
            break;
        case kTexBark:
            m = 0.75f + 0.4f * vnoise(u * 25, v * 3, t.seed);
            break;
        case kTexLeaves:
            m = 0.6f + 0.65f * vnoise(u * 5, v * 5, t.seed) * (0.7f + 0.3f * vnoise(u * 19, v * 19, t.seed + 3));
            break;
        case kTexCloth:
            m = 0.9f + 0.2f * vnoise(u * 14, v * 14, t.seed);
            break;
    }
    bgr[0] = clamp8(rgb[2] * m);
    bgr[1] = clamp8(rgb[1] * m);
    bgr[2] = clamp8(rgb[0] * m);
}

namespace {

// Albedo of the ground at (x, y) (0..255 RGB).
void ground_albedo(const RoadLayout& R, double x, double y, uint64_t seed, float* rgb) {
    const double hw = R.main_hw(), hwc = R.cross_hw();
    auto asphalt = [&](float* o) {
        float a = 86 + 24 * (fbm(x * 0.4, y * 0.4, seed) - 0.5f) + 16 * (vnoise(x * 9, y * 9, seed + 5) - 0.5f);
        if (vnoise(x * 0.07, y * 0.11, seed + 9) > 0.7f) a *= 0.86f;  // repaired patches
        o[0] = a, o[1] = a, o[2] = a * 1.04f;
    };
    auto paint = [&](float* o, bool yellow) {
        float wear = 0.72f + 0.28f * vnoise(x * 2.5, y * 2.5, seed + 11);
        float base[3] = {o[0], o[1], o[2]};
        float col[3] = {228, 228, 222};
        if (yellow) col[0] = 215, col[1] = 178, col[2] = 55;
        for (int i = 0; i < 3; ++i) o[i] = base[i] + (col[i] - base[i]) * wear;
    };
    // Markings of a road seen in its own frame: s along, d across (signed), crosswalk zones.
    auto mark = [&](double s, double d, double hw_, int lanes, bool zone, bool stop) -> int {
        double ad = std::fabs(d);
        if (zone && ad < hw_ - 0.4) return fract((d + 100) / 1.0) < 0.5 ? 1 : 0;
        if (stop && ad < hw_ - 0.3) return 1;
        if (std::fabs(ad - 0.15) < 0.07) return 2;
        if (std::fabs(ad - (hw_ - 0.25)) < 0.08) return 1;
        for (int k = 1; k < lanes; ++k)
            if (std::fabs(ad - (R.median / 2 + k * R.lane_w)) < 0.075 && fract(s / 9.0) < 0.34) return 1;
        return 0;
    };
    bool om = R.on_main(x, y), oc = R.on_cross(x, y);
    if (om || oc) {
        asphalt(rgb);
        int m = 0;
        if (om && !oc) {
            double dx = x - R.cross_x, dy = y - R.main_y;
            bool zone = R.cross ? (std::fabs(dx) > hwc + 1.5 && std::fabs(dx) < hwc + 5.5)
                                : std::fabs(x - R.midblock_x) < 2.0;
            bool stop = R.cross && ((dy < 0 && dx < -hwc - 6.0 && dx > -hwc - 6.4) ||
                                    (dy > 0 && dx > hwc + 6.0 && dx < hwc + 6.4));
            m = mark(x, dy, hw, R.main_lanes, zone, stop);
        } else if (oc && !om) {
            double dy = y - R.main_y, dx = x - R.cross_x;
            bool zone = std::fabs(dy) > hw + 1.5 && std::fabs(dy) < hw + 5.5;
            bool stop = (dx > 0 && dy < -hw - 6.0 && dy > -hw - 6.4) || (dx < 0 && dy > hw + 6.0 && dy < hw + 6.4);
            m = mark(y, dx, hwc, R.cross_lanes, zone, stop);
        }
        if (m) paint(rgb, m == 2);
        return;
    }
    if (R.on_sidewalk(x, y)) {
        double ay = std::fabs(y - R.main_y), ax = std::fabs(x - R.cross_x);
        bool curb = (ay > hw && ay < hw + 0.25) || (R.cross && ax > hwc && ax < hwc + 0.25);
        float n = 0.92f + 0.16f * vnoise(x * 3, y * 3, seed + 21);
        float base = curb ? 196 : 172;
        bool joint = fract(x / 0.6) < 0.05 || fract(y / 0.6) < 0.05;
        if (joint && !curb) base *= 0.82f;
        rgb[0] = base * n, rgb[1] = base * 0.98f * n, rgb[2] = base * 0.94f * n;
        return;
    }
    float n = fbm(x * 0.3, y * 0.3, seed + 31);
    float fine = vnoise(x * 6, y * 6, seed + 33);
    if (R.ground_kind == 0) {
        rgb[0] = 62 + 40 * n + 12 * fine, rgb[1] = 96 + 50 * n + 14 * fine, rgb[2] = 42 + 20 * n;
    } else if (R.ground_kind == 1) {
        rgb[0] = 125 + 40 * n + 10 * fine, rgb[1] = 106 + 32 * n + 9 * fine, rgb[2] = 80 + 25 * n;
    } else {
        bool joint = fract(x / 2.0) < 0.03 || fract(y / 2.0) < 0.03;
        float b = (joint ? 118.0f : 150.0f) + 20 * n;
        rgb[0] = b, rgb[1] = b * 0.97f, rgb[2] = b * 0.92f;
    }
}

void sky_rgb(V3 d, bool night, uint64_t seed, float* rgb) {
    double t = std::clamp(d.z * 3.0, 0.0, 1.0);
    if (night) {
        rgb[0] = (float)(16 - 10 * t), rgb[1] = (float)(18 - 11 * t), rgb[2] = (float)(34 - 18 * t);
        return;
    }
    rgb[0] = (float)(212 - 100 * t), rgb[1] = (float)(224 - 74 * t), rgb[2] = (float)(236 - 24 * t);
    if (d.z > 0.01) {
        float c = fbm(d.x / d.z * 0.8, d.y / d.z * 0.8, seed + 41);
        float a = std::clamp((c - 0.55f) * 2.5f, 0.0f, 0.8f);
        for (int i = 0; i < 3; ++i) rgb[i] = rgb[i] + (245 - rgb[i]) * a;
    }
}

struct Builder {
    CameraScene& S;
    Rng& rng;
    uint32_t seed_counter = 1;
    // Adds shadow hull and obstacle footprint of the triangles added since `first`.
    void finish(size_t first, bool obstacle) {
        std::vector<std::array<double, 2>> pts;
        double x0 = 1e30, y0 = 1e30, x1 = -1e30, y1 = -1e30;
        const V3 s = S.day.sun;
        for (size_t i = first; i < S.statics.size(); ++i)
            for (const V3& p : S.statics[i].p) {
                double k = p.z / s.z;
                pts.push_back({p.x - s.x * k, p.y - s.y * k});
                pts.push_back({p.x, p.y});
                x0 = std::min(x0, p.x), x1 = std::max(x1, p.x), y0 = std::min(y0, p.y), y1 = std::max(y1, p.y);
            }
        std::vector<double> h = convex_hull(pts);
        if (!h.empty()) {
            std::array<double, 4> b{1e30, 1e30, -1e30, -1e30};
            for (size_t i = 0; i < h.size(); i += 2)
                b[0] = std::min(b[0], h[i]), b[1] = std::min(b[1], h[i + 1]), b[2] = std::max(b[2], h[i]),
                b[3] = std::max(b[3], h[i + 1]);
            S.shadow_hulls.push_back(std::move(h));
            S.hull_bounds.push_back(b);
        }
        if (obstacle) S.obstacles.push_back({(x0 + x1) / 2, (y0 + y1) / 2, x1 - x0 + 0.4, y1 - y0 + 0.4, 0.0});
    }
    bool near_camera(double x0, double x1, double y0, double y1) const {
        return S.cam.pos.x > x0 - 3 && S.cam.pos.x < x1 + 3 && S.cam.pos.y > y0 - 3 && S.cam.pos.y < y1 + 3;
    }
    void building(double x0, double x1, double y0, double y1, double h) {
        if (near_camera(x0, x1, std::min(y0, y1), std::max(y0, y1))) return;
        static const float pal[6][3] = {{190, 180, 165}, {160, 150, 140}, {205, 200, 190},
                                        {150, 120, 100}, {120, 130, 140}, {215, 205, 180}};
        const float* c = pal[rng.below(6)];
        float k = (float)rng.range(0.85, 1.1);
        size_t first = S.statics.size();
        add_box(S.statics, Pose{}, x0, x1, std::min(y0, y1), std::max(y0, y1), 0, h,
                mat(c[0] * k, c[1] * k, c[2] * k, kTexFacade, false, seed_counter++));
        finish(first, true);
    }
    // Clutter right in front of the lens would hide the scene (the camera's own mast is not drawn).
    bool too_close(double x, double y, double r = 10.0) const {
        return std::hypot(x - S.cam.pos.x, y - S.cam.pos.y) < r;
    }
    void lamp(double x, double y, double side) {
        if (too_close(x, y)) return;
        double h = rng.range(7.5, 10), arm = rng.range(1.5, 2.8);
        size_t first = S.statics.size();
        Material pole = mat(95, 98, 102, kTexPlain, false, seed_counter++);
        add_box(S.statics, Pose{}, x - 0.1, x + 0.1, y - 0.1, y + 0.1, 0, h, pole);
        double ya = y - side * arm;
        add_box(S.statics, Pose{}, x - 0.06, x + 0.06, std::min(y, ya), std::max(y, ya), h - 0.12, h, pole);
        add_box(S.statics, Pose{}, x - 0.3, x + 0.3, ya - 0.18, ya + 0.18, h - 0.3, h - 0.1,
                mat(255, 236, 190, kTexPlain, true));
        finish(first, true);
        S.lamps.push_back({{x, ya, h - 0.3}, {255, 205, 150}, 13.0});
    }
    void tree(double x, double y) {
        if (too_close(x, y, 18.0)) return;  // a crown near the lens would fill the frame
        double th = rng.range(1.8, 3.0), r = rng.range(1.2, 2.3), ch = rng.range(2.5, 4.5);
        size_t first = S.statics.size();
        add_box(S.statics, Pose{}, x - 0.16, x + 0.16, y - 0.16, y + 0.16, 0, th + 0.5,
                mat(95, 72, 50, kTexBark, false, seed_counter++));
        float g = (float)rng.range(0.8, 1.15);
        Material leaves = mat(60 * g, 105 * g, 45 * g, kTexLeaves, false, seed_counter++);
        add_prism(S.statics, Pose{x, y, 0, rng.range(0, 1)}, {0, 0, th + ch * 0.3}, 2, r * 0.7, r, ch * 0.3, 8, leaves);
        add_prism(S.statics, Pose{x, y, 0, rng.range(0, 1)}, {0, 0, th + ch * 0.8}, 2, r, r * 0.35, ch * 0.2, 8, leaves);
        finish(first, true);
    }
    void clutter(double x, double y) {
        if (too_close(x, y)) return;
        size_t first = S.statics.size();
        int kind = rng.below(4);
        double yaw = rng.range(-0.2, 0.2);
        Pose p{x, y, 0, yaw};
        if (kind == 0) {  // bin
            add_prism(S.statics, p, {0, 0, 0.5}, 2, 0.3, 0.3, 0.5, 8, mat(40, 110, 70, kTexPlain, false, seed_counter++));
        } else if (kind == 1) {  // bench
            Material wood = mat(140, 100, 60, kTexPlain, false, seed_counter++);
            add_box(S.statics, p, -0.9, 0.9, -0.25, 0.25, 0.4, 0.48, wood);
            add_box(S.statics, p, -0.9, 0.9, 0.2, 0.27, 0.48, 0.9, wood);
            add_box(S.statics, p, -0.8, -0.7, -0.2, 0.2, 0, 0.4, wood);
            add_box(S.statics, p, 0.7, 0.8, -0.2, 0.2, 0, 0.4, wood);
        } else if (kind == 2) {  // sign
            add_box(S.statics, p, -0.04, 0.04, -0.04, 0.04, 0, 2.6, mat(120, 120, 125));
            add_box(S.statics, p, -0.03, 0.03, -0.4, 0.4, 2.2, 3.0, mat(30, 80, 170, kTexPlain, false, seed_counter++));
        } else {  // electrical cabinet
            add_box(S.statics, p, -0.4, 0.4, -0.3, 0.3, 0, 1.4, mat(150, 155, 150, kTexPlain, false, seed_counter++));
        }
        finish(first, true);
    }
};

}  // namespace

void render_background(CameraScene& S, uint64_t seed) {
    const SynCam& c = S.cam;
    const RoadLayout& R = S.road;
    const int W = c.W, H = c.H;
    const int index = S.index;
    // Background: ground and sky per pixel (2x2 supersampled), then the clutter z-buffered.
    const size_t npx = (size_t)W * H;
    S.bg_day.assign(npx * 3, 0);
    S.bg_night.assign(npx * 3, 0);
    S.bg_ground.assign(npx, 0);
    S.bg_depth.assign(npx, std::numeric_limits<float>::infinity());
    const uint64_t gseed = seed * 31 + (uint64_t)index;
    parallel_for(H, [&](int64_t py) {
        for (int px = 0; px < W; ++px) {
            float acc_d[3] = {0, 0, 0}, acc_n[3] = {0, 0, 0};
            for (int s = 0; s < 4; ++s) {
                double sx = px + 0.25 + 0.5 * (s & 1), sy2 = py + 0.25 + 0.5 * (s >> 1);
                V3 d = c.ray(sx, sy2);
                float cd[3], cn[3];
                double tg = d.z < -1e-6 ? -c.pos.z / d.z : -1;
                if (tg > 0 && tg * norm(d) < 3000) {
                    V3 g = c.pos + d * tg;
                    float alb[3];
                    ground_albedo(R, g.x, g.y, gseed, alb);
                    bool shadow = false;
                    for (size_t k = 0; k < S.shadow_hulls.size() && !shadow; ++k) {
                        const auto& b = S.hull_bounds[k];
                        if (g.x < b[0] || g.x > b[2] || g.y < b[1] || g.y > b[3]) continue;
                        shadow = in_hull(S.shadow_hulls[k], g.x, g.y);
                    }
                    double dist = tg * norm(d);
                    float hd = (float)(1.0 - std::exp(-dist / 550.0)), hn = (float)(1.0 - std::exp(-dist / 250.0));
                    float lit = (float)S.day.sun.z * (shadow ? 0.0f : 1.0f);
                    float kn[3] = {S.night.ambient[0], S.night.ambient[1], S.night.ambient[2]};
                    for (const Light& l : S.lamps) {
                        V3 dl = l.pos - g;
                        double dd = norm(dl);
                        double f = (dl.z / dd) / (1.0 + dd * dd / (l.radius * l.radius));
                        for (int i = 0; i < 3; ++i) kn[i] += (float)(1.1 * f) * l.rgb[i] / 255.0f;
                    }
                    for (int i = 0; i < 3; ++i) {
                        float kd = S.day.ambient[i] + S.day.sun_rgb[i] * lit;
                        cd[i] = alb[i] * kd * (1 - hd) + S.day.haze[i] * hd;
                        cn[i] = alb[i] * kn[i] * (1 - hn) + S.night.haze[i] * hn;
                    }
                } else {
                    V3 dn = normalized(d);
                    sky_rgb(dn, false, gseed, cd);
                    sky_rgb(dn, true, gseed, cn);
                }
                for (int i = 0; i < 3; ++i) acc_d[i] += cd[i], acc_n[i] += cn[i];
            }
            size_t o = (size_t)py * W + px;
            for (int i = 0; i < 3; ++i) {
                S.bg_day[o * 3 + 2 - i] = clamp8(acc_d[i] * 0.25f);
                S.bg_night[o * 3 + 2 - i] = clamp8(acc_n[i] * 0.25f);
            }
            V3 d = c.ray(px + 0.5, py + 0.5);
            if (d.z < -1e-6) {
                double tg = -c.pos.z / d.z;
                V3 g = c.pos + d * tg;
                double z = c.to_cam(g).z;
                if (z < 3000) {
                    S.bg_depth[o] = (float)z;
                    S.bg_ground[o] = 1;
                }
            }
        }
    });
    for (const Tri& t : S.statics) {
        V3 pc[3] = {c.to_cam(t.p[0]), c.to_cam(t.p[1]), c.to_cam(t.p[2])};
        SV sv[2][3];
        int n = clip_project(c, pc, t.u, t.v, sv);
        if (!n) continue;
        float bd[3], bn[3];
        shade_base(t, S.day, c, bd);
        shade_base(t, S.night, c, bn);
        for (int k = 0; k < n; ++k)
            raster_tri(sv[k][0], sv[k][1], sv[k][2], 0, 0, W, H, [&](int px, int py, float z, float u, float v) {
                size_t o = (size_t)py * W + px;
                if (!(z < S.bg_depth[o])) return;
                S.bg_depth[o] = z;
                S.bg_ground[o] = 0;
                shade_pixel(t, bd, u, v, false, &S.bg_day[o * 3]);
                shade_pixel(t, bn, u, v, true, &S.bg_night[o * 3]);
            });
    }
}

CameraScene drifted_scene(const CameraScene& base, uint64_t seed, double tilt_deg) {
    CameraScene S = base;  // same lamps (Lighting holds them by value)
    SynCam& c = S.cam;
    // R' = Rx(tilt) R: the camera turns about its own x axis (positive = looks further down).
    const double a = tilt_deg * kDeg, ca = std::cos(a), sa = std::sin(a);
    double Rn[9];
    for (int j = 0; j < 3; ++j) {
        Rn[j] = c.R[j];
        Rn[3 + j] = ca * c.R[3 + j] - sa * c.R[6 + j];
        Rn[6 + j] = sa * c.R[3 + j] + ca * c.R[6 + j];
    }
    for (int i = 0; i < 9; ++i) c.R[i] = Rn[i];
    for (int i = 0; i < 3; ++i) c.t[i] = -(c.R[3 * i] * c.pos.x + c.R[3 * i + 1] * c.pos.y + c.R[3 * i + 2] * c.pos.z);
    S.pitch = base.pitch + a;
    render_background(S, seed);
    return S;
}

CameraScene make_camera_scene(uint64_t seed, int index, int W, int H) {
    CameraScene S;
    S.index = index;
    Rng rng(seed * 1000003ull + (uint64_t)index * 7919ull + 17);
    RoadLayout& R = S.road;
    R.main_lanes = 2 + rng.below(2);
    R.cross_lanes = 1 + rng.below(2);
    R.walk_w = rng.range(2.5, 4.5);
    R.ground_kind = rng.below(3);
    // Pose: mast height 4-9 m, pitch 8-30 deg down, small roll, yaw towards the road.
    S.height = rng.range(4.0, 9.0);
    S.pitch = rng.range(8.0, 30.0) * kDeg;
    S.roll = std::clamp(rng.normal(0, 0.8), -2.0, 2.0) * kDeg;
    double hw = R.main_hw();
    if (rng.chance(0.5))
        R.main_y = (rng.chance(0.5) ? 1 : -1) * (hw + rng.range(1.0, 5.0));  // camera beside the road
    else
        R.main_y = rng.range(-0.6, 0.6) * hw;  // camera on a gantry over the road
    S.yaw = std::atan2(R.main_y, 40.0) * rng.range(0.3, 1.0) + rng.range(-5.0, 5.0) * kDeg;
    double look = S.height / std::tan(S.pitch);  // ground distance of the optical axis
    R.cross = rng.chance(0.65);
    R.cross_x = std::clamp(look * rng.range(0.9, 1.7), 18.0, 85.0);
    R.midblock_x = std::clamp(look * rng.range(0.7, 1.3), 12.0, 60.0);

    SynCam& c = S.cam;
    c.W = W, c.H = H;
    double fx = rng.range(2100, 2200), fy = fx * rng.range(0.997, 1.006);
    c.fx = fx * W / 1920.0, c.fy = fy * H / 1080.0;
    c.cx = (960 + rng.range(-25, 25)) * W / 1920.0, c.cy = (540 + rng.range(-20, 20)) * H / 1080.0;
    c.pos = {rng.range(-3.0, 0.0), rng.range(-1.0, 1.0), S.height};
    double cp = std::cos(S.pitch), sp = std::sin(S.pitch), cy_ = std::cos(S.yaw), sy = std::sin(S.yaw);
    V3 f{cp * cy_, cp * sy, -sp};
    V3 r0{sy, -cy_, 0};
    V3 d0 = cross(f, r0);
    double cr = std::cos(S.roll), sr = std::sin(S.roll);
    V3 xr = r0 * cr + d0 * sr, yd = r0 * (-sr) + d0 * cr;
    const V3 rows[3] = {xr, yd, f};
    for (int i = 0; i < 3; ++i) {
        c.R[3 * i] = rows[i].x, c.R[3 * i + 1] = rows[i].y, c.R[3 * i + 2] = rows[i].z;
        c.t[i] = -(rows[i].x * c.pos.x + rows[i].y * c.pos.y + rows[i].z * c.pos.z);
    }

    // Lighting (fixed per camera; night is the same scene with lamps on).
    double az = rng.range(0, 6.283185307179586), el = rng.range(25.0, 65.0) * kDeg;
    S.day.sun = {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
    float ambient[3] = {0.46f, 0.48f, 0.54f}, sun_rgb[3] = {0.62f, 0.58f, 0.50f}, haze[3] = {205, 212, 222};
    for (int i = 0; i < 3; ++i) S.day.ambient[i] = ambient[i], S.day.sun_rgb[i] = sun_rgb[i], S.day.haze[i] = haze[i];
    S.night = S.day;
    S.night.night = true;
    float na[3] = {0.13f, 0.14f, 0.19f}, nh[3] = {18, 20, 30};
    for (int i = 0; i < 3; ++i) S.night.ambient[i] = na[i], S.night.sun_rgb[i] = 0, S.night.haze[i] = nh[i];

    // Static clutter.
    Builder B{S, rng};
    const double hwc = R.cross_hw();
    auto in_cross_corridor = [&](double x0, double x1, double margin) {
        return R.cross && x1 > R.cross_x - hwc - R.walk_w - margin && x0 < R.cross_x + hwc + R.walk_w + margin;
    };
    for (int side = -1; side <= 1; side += 2) {
        double edge = R.main_y + side * (hw + R.walk_w);
        for (double x = -30; x < 230;) {
            double len = rng.range(12, 40), gap = rng.range(2, 12);
            double set = rng.range(2, 12), depth = rng.range(10, 25), h = rng.range(6, 35);
            if (!in_cross_corridor(x, x + len, 2) && rng.chance(0.85))
                B.building(x, x + len, edge + side * set, edge + side * (set + depth), h);
            x += len + gap;
        }
        for (double x = -20 + rng.range(0, 10); x < 200; x += rng.range(25, 35))
            if (!in_cross_corridor(x, x, 1)) B.lamp(x, R.main_y + side * (hw + 0.5), side);
        for (double x = -20 + rng.range(0, 5); x < 160; x += rng.range(7, 12)) {
            if (in_cross_corridor(x, x, 3) || !rng.chance(0.6)) continue;
            bool clash = false;
            for (const Light& l : S.lamps) clash |= std::fabs(l.pos.x - x) < 2.0 && std::fabs(l.pos.y - R.main_y) > 0;
            if (!clash) B.tree(x, R.main_y + side * (hw + R.walk_w - 0.7));
        }
        for (int k = 0; k < 4; ++k) {
            double x = rng.range(-5, 120);
            if (!in_cross_corridor(x, x, 2)) B.clutter(x, R.main_y + side * (hw + R.walk_w * rng.range(0.55, 0.8)));
        }
        if (R.cross) {  // buildings along the crossing road, beyond the main road's sidewalks
            double ex = R.cross_x + side * (hwc + R.walk_w);
            for (int s2 = -1; s2 <= 1; s2 += 2)
                for (double y = hw + R.walk_w + rng.range(3, 8); y < 140;) {
                    double len = rng.range(12, 35), set = rng.range(2, 10), depth = rng.range(10, 20);
                    B.building(ex + side * set, ex + side * (set + depth), R.main_y + s2 * y, R.main_y + s2 * (y + len),
                               rng.range(6, 30));
                    y += len + rng.range(3, 10);
                }
        }
    }
    if (rng.chance(0.4)) {  // median fence, open at crosswalks and the intersection
        Material fence = mat(175, 175, 165, kTexPlain, false, 99);
        for (double x = 0; x < 150; x += 10) {
            if (in_cross_corridor(x, x + 10, 6) || (!R.cross && std::fabs(x + 5 - R.midblock_x) < 8)) continue;
            size_t first = S.statics.size();
            add_box(S.statics, Pose{}, x, x + 9.8, R.main_y - 0.06, R.main_y + 0.06, 0, 0.9, fence);
            B.finish(first, true);
        }
    }
    for (int k = 0; k < 6; ++k) {  // distant skyline closes the horizon
        double y0 = rng.range(-250, 200);
        B.building(rng.range(260, 300), rng.range(310, 340), y0, y0 + rng.range(20, 60), rng.range(15, 70));
    }
    // Parked cars and vans along the outer lane edges, clear of crosswalks and the intersection.
    for (int k = 0, n = 2 + rng.below(6); k < n; ++k) {
        bool van = rng.chance(0.3);
        double l = van ? rng.range(4.6, 5.4) : rng.range(4.1, 4.9), w = van ? rng.range(1.88, 2.05) : rng.range(1.72, 1.95);
        double h = van ? rng.range(1.85, 2.25) : rng.range(1.40, 1.62);
        int side = rng.chance(0.5) ? 1 : -1;
        double x = c.pos.x + rng.range(10, 90), y = R.main_y + side * (hw - w / 2 - 0.35);
        if (in_cross_corridor(x - l, x + l, 2) || (!R.cross && std::fabs(x - R.midblock_x) < 6)) continue;
        double yaw = (side > 0 ? 3.14159265358979323846 : 0.0) + rng.normal(0, 0.02);
        bool ok = true;
        for (const auto& q : S.parked) ok &= std::fabs(q.x - x) > (q.l + l) / 2 + 1.0 || std::fabs(q.y - y) > 1.0;
        double ch = std::cos(yaw), sh = std::sin(yaw);
        for (int i = 0; i < 4 && ok; ++i) {  // every corner well in front of the camera
            double lx = (i & 1 ? 0.5 : -0.5) * l, ly = (i & 2 ? 0.5 : -0.5) * w;
            ok = c.to_cam({x + ch * lx - sh * ly, y + sh * lx + ch * ly, 0}).z > 2.0;
        }
        V3 pc = c.to_cam({x, y, h / 2});  // and in view (most of them are worth a label)
        ok &= pc.z > 2.0 && std::fabs(c.fx * pc.x / pc.z + c.cx - W / 2.0) < 0.45 * W &&
              c.fy * pc.y / pc.z + c.cy < H && c.fy * pc.y / pc.z + c.cy > 0;
        if (ok) S.parked.push_back({van ? "Van" : "Car", x, y, yaw, l, w, h, rng.next()});
    }
    S.day.lights = S.lamps;
    S.night.lights = S.lamps;

    render_background(S, seed);
    return S;
}

}  // namespace p3d::synth
