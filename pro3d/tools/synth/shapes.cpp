// Mesh primitives. Every quad is split into two triangles sharing its outward normal (oriented
// away from the primitive centre) and metric (u, v) coordinates along its first two edges.
#include "pro3d/tools/synth/shapes.h"

#pragma GCC optimize("fp-contract=off")  // same bytes for any -march (docs/synroad.md)

namespace p3d::synth {

Material mat(float r, float g, float b, uint8_t tex, bool emissive, uint32_t seed) {
    Material m;
    m.rgb[0] = r, m.rgb[1] = g, m.rgb[2] = b;
    m.tex = tex;
    m.emissive = emissive;
    m.seed = seed;
    return m;
}

namespace {

void add_tri(Mesh& m, V3 a, V3 b, V3 c, const float* uv, V3 n, const Material& mt) {
    Tri t;
    t.p[0] = a, t.p[1] = b, t.p[2] = c;
    for (int i = 0; i < 3; ++i) t.u[i] = uv[2 * i], t.v[i] = uv[2 * i + 1];
    for (int i = 0; i < 3; ++i) t.rgb[i] = mt.rgb[i];
    t.n = n;
    t.tex = mt.tex;
    t.emissive = mt.emissive;
    t.seed = mt.seed;
    m.push_back(t);
}

// Quad q0 q1 q2 q3 (in order around the face), normal pointing away from `centre`.
void add_quad(Mesh& m, V3 q0, V3 q1, V3 q2, V3 q3, V3 centre, const Material& mt) {
    V3 n = normalized(cross(q1 - q0, q3 - q0));
    if (norm(n) == 0) n = normalized(cross(q2 - q1, q3 - q1));
    V3 fc = (q0 + q1 + q2 + q3) * 0.25;
    if (dot(n, fc - centre) < 0) n = n * -1.0;
    V3 e1 = normalized(q1 - q0);
    V3 e2 = normalized(cross(n, e1));
    auto uv = [&](V3 p, float* o) {
        o[0] = (float)dot(p - q0, e1);
        o[1] = (float)std::fabs(dot(p - q0, e2));
    };
    float a[6], b[6];
    uv(q0, a), uv(q1, a + 2), uv(q2, a + 4);
    uv(q0, b), uv(q2, b + 2), uv(q3, b + 4);
    add_tri(m, q0, q1, q2, a, n, mt);
    add_tri(m, q0, q2, q3, b, n, mt);
}

}  // namespace

void add_frustum(Mesh& m, const Pose& pose, double bx0, double bx1, double by0, double by1, double z0, double tx0,
                 double tx1, double ty0, double ty1, double z1, const Material& mt) {
    V3 b[4] = {pose.apply({bx0, by0, z0}), pose.apply({bx1, by0, z0}), pose.apply({bx1, by1, z0}),
               pose.apply({bx0, by1, z0})};
    V3 t[4] = {pose.apply({tx0, ty0, z1}), pose.apply({tx1, ty0, z1}), pose.apply({tx1, ty1, z1}),
               pose.apply({tx0, ty1, z1})};
    V3 c = pose.apply({(bx0 + bx1 + tx0 + tx1) / 4, (by0 + by1 + ty0 + ty1) / 4, (z0 + z1) / 2});
    add_quad(m, b[0], b[1], b[2], b[3], c, mt);  // bottom
    add_quad(m, t[0], t[1], t[2], t[3], c, mt);  // top
    for (int i = 0; i < 4; ++i) {
        int j = (i + 1) % 4;
        // Side faces: u along the bottom edge, v upwards (window rows, bark).
        add_quad(m, b[i], b[j], t[j], t[i], c, mt);
    }
}

void add_prism(Mesh& m, const Pose& pose, V3 c, int axis, double r0, double r1, double half, int sides,
               const Material& mt) {
    auto local = [&](double a, double r, double h) -> V3 {
        double ca = std::cos(a) * r, sa = std::sin(a) * r;
        if (axis == 0) return {c.x + h, c.y + ca, c.z + sa};
        if (axis == 1) return {c.x + ca, c.y + h, c.z + sa};
        return {c.x + ca, c.y + sa, c.z + h};
    };
    V3 centre = pose.apply(c);
    V3 cap0 = pose.apply(local(0, 0, -half)), cap1 = pose.apply(local(0, 0, half));
    const double step = 6.283185307179586 / sides;
    for (int i = 0; i < sides; ++i) {
        double a0 = i * step, a1 = (i + 1) * step;
        V3 p0 = pose.apply(local(a0, r0, -half)), p1 = pose.apply(local(a1, r0, -half));
        V3 q0 = pose.apply(local(a0, r1, half)), q1 = pose.apply(local(a1, r1, half));
        add_quad(m, p0, p1, q1, q0, centre, mt);
        V3 n0 = normalized(cap0 - centre), n1 = normalized(cap1 - centre);
        float uv[6] = {0, 0, 0.1f, 0, 0, 0.1f};
        if (r0 > 0) add_tri(m, cap0, p1, p0, uv, norm(n0) > 0 ? n0 : V3{0, 0, -1}, mt);
        if (r1 > 0) add_tri(m, cap1, q0, q1, uv, norm(n1) > 0 ? n1 : V3{0, 0, 1}, mt);
    }
}

}  // namespace p3d::synth
