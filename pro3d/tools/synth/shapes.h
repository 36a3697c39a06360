#pragma once
// Mesh primitives for SynRoad objects: boxes with a (possibly smaller) top rectangle and
// n-sided prisms (wheels, heads, trunks, crowns), placed with an object pose.
#include "pro3d/tools/synth/raster.h"

// Same rounding for any -march: no fused multiply-add in SynRoad code (docs/synroad.md).
#pragma GCC push_options
#pragma GCC optimize("fp-contract=off")

namespace p3d::synth {

// Local frame: x forward (length), y left, z up; origin at the bottom centre of the object.
struct Pose {
    double x = 0, y = 0, z = 0, yaw = 0;
    V3 apply(V3 p) const {
        double c = std::cos(yaw), s = std::sin(yaw);
        return {x + c * p.x - s * p.y, y + s * p.x + c * p.y, z + p.z};
    }
};

struct Material {
    float rgb[3] = {128, 128, 128};
    uint8_t tex = kTexPlain;
    bool emissive = false;
    uint32_t seed = 0;
};
Material mat(float r, float g, float b, uint8_t tex = kTexPlain, bool emissive = false, uint32_t seed = 0);

// Frustum box: bottom rectangle [bx0,bx1] x [by0,by1] at z0, top rectangle [tx0,tx1] x [ty0,ty1]
// at z1 (equal rectangles give a box). Six quads.
void add_frustum(Mesh& m, const Pose& pose, double bx0, double bx1, double by0, double by1, double z0, double tx0,
                 double tx1, double ty0, double ty1, double z1, const Material& mt);
inline void add_box(Mesh& m, const Pose& pose, double x0, double x1, double y0, double y1, double z0, double z1,
                    const Material& mt) {
    add_frustum(m, pose, x0, x1, y0, y1, z0, x0, x1, y0, y1, z1, mt);
}
// Prism with `sides` faces around `axis` (0 x, 1 y, 2 z) through local `c`, radius r0 at the
// -half end and r1 at the +half end (a truncated cone for r0 != r1), with both caps.
void add_prism(Mesh& m, const Pose& pose, V3 c, int axis, double r0, double r1, double half, int sides,
               const Material& mt);

}  // namespace p3d::synth

#pragma GCC pop_options
