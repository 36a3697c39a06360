// Box overlaps. Sutherland-Hodgman clipping of one rectangle by the other: points on a shared
// edge count as inside (>= 0), so coincident or touching boxes keep their exact common area.
#include "pro3d/tools/eval/iou.h"

#include <algorithm>
#include <cmath>

namespace p3d::eval {

double iou_2d(const Box2D& a, const Box2D& b) {
    double iw = std::min(a[2], b[2]) - std::max(a[0], b[0]);
    double ih = std::min(a[3], b[3]) - std::max(a[1], b[1]);
    if (iw <= 0 || ih <= 0) return 0.0;
    double inter = iw * ih;
    double ua = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    return ua > 0 ? inter / ua : 0.0;
}

double overlap_over_first(const Box2D& det, const Box2D& dc) {
    double iw = std::min(det[2], dc[2]) - std::max(det[0], dc[0]);
    double ih = std::min(det[3], dc[3]) - std::max(det[1], dc[1]);
    if (iw <= 0 || ih <= 0) return 0.0;
    double area = (det[2] - det[0]) * (det[3] - det[1]);
    return area > 0 ? iw * ih / area : 0.0;
}

std::array<std::array<double, 2>, 4> bev_corners(const BevBox& b) {
    double c = std::cos(b.ry), s = std::sin(b.ry);
    const double ax[4] = {-b.l / 2, -b.l / 2, b.l / 2, b.l / 2};
    const double bx[4] = {-b.w / 2, b.w / 2, b.w / 2, -b.w / 2};
    std::array<std::array<double, 2>, 4> out;
    for (int i = 0; i < 4; ++i) out[i] = {b.x + c * ax[i] + s * bx[i], b.z - s * ax[i] + c * bx[i]};
    return out;
}

namespace {

struct Pt {
    double x, y;
};

double cross(Pt o, Pt a, Pt b) { return (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x); }

double poly_area(const Pt* p, int n) {
    double s = 0;
    for (int i = 0; i < n; ++i) {
        const Pt& a = p[i];
        const Pt& b = p[(i + 1) % n];
        s += a.x * b.y - b.x * a.y;
    }
    return s / 2;
}

// Corners counter-clockwise.
int ccw_corners(const BevBox& b, Pt* out) {
    auto c = bev_corners(b);
    for (int i = 0; i < 4; ++i) out[i] = {c[i][0], c[i][1]};
    if (poly_area(out, 4) < 0) std::reverse(out, out + 4);
    return 4;
}

}  // namespace

double bev_intersection(const BevBox& a, const BevBox& b) {
    if (!(a.l > 0 && a.w > 0 && b.l > 0 && b.w > 0)) return 0.0;
    Pt pa[4], pb[4];
    ccw_corners(a, pa);
    ccw_corners(b, pb);
    // A convex quad clipped by 4 half-planes has at most 8 vertices.
    Pt buf0[16], buf1[16];
    int n = 4;
    std::copy(pa, pa + 4, buf0);
    Pt* cur = buf0;
    Pt* nxt = buf1;
    for (int e = 0; e < 4 && n > 0; ++e) {
        Pt p0 = pb[e], p1 = pb[(e + 1) % 4];
        int m = 0;
        for (int i = 0; i < n; ++i) {
            Pt s = cur[i], t = cur[(i + 1) % n];
            double ds = cross(p0, p1, s), dt = cross(p0, p1, t);
            bool in_s = ds >= 0, in_t = dt >= 0;
            if (in_s) nxt[m++] = s;
            if (in_s != in_t) {
                double k = ds / (ds - dt);
                nxt[m++] = {s.x + k * (t.x - s.x), s.y + k * (t.y - s.y)};
            }
        }
        n = m;
        std::swap(cur, nxt);
    }
    if (n < 3) return 0.0;
    return std::max(0.0, poly_area(cur, n));
}

double iou_bev(const BevBox& a, const BevBox& b) {
    double inter = bev_intersection(a, b);
    if (inter <= 0) return 0.0;
    double ua = a.l * a.w + b.l * b.w - inter;
    return ua > 0 ? inter / ua : 0.0;
}

double iou_3d(const Box3D& a, const Box3D& b) {
    double inter = bev_intersection(a.bev(), b.bev());
    if (inter <= 0) return 0.0;
    double iw = std::min(a.y, b.y) - std::max(a.y - a.h, b.y - b.h);
    if (iw <= 0) return 0.0;
    double inc = iw * inter;
    double ua = a.l * a.h * a.w + b.l * b.h * b.w - inc;
    return ua > 0 ? inc / ua : 0.0;
}

}  // namespace p3d::eval
