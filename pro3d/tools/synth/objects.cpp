// Dynamic objects: class sizes (DAIR-V2X-I-like), placement rules, and box/prism meshes.
#include "pro3d/tools/synth/objects.h"

#include <algorithm>
#include <cmath>

#include "pro3d/tools/synth/shapes.h"

#pragma GCC optimize("fp-contract=off")  // same bytes for any -march (docs/synroad.md)

namespace p3d::synth {

namespace {

constexpr double kPi = 3.14159265358979323846;

struct SizeRange {
    const char* type;
    double l0, l1, w0, w1, h0, h1;
};
const SizeRange kSizes[] = {
    {"Car", 4.1, 4.9, 1.72, 1.95, 1.40, 1.62},        {"Van", 4.6, 5.4, 1.88, 2.05, 1.85, 2.25},
    {"Truck", 6.0, 10.5, 2.30, 2.55, 2.70, 3.60},      {"Bus", 10.0, 12.5, 2.45, 2.60, 3.00, 3.40},
    {"Cyclist", 1.65, 1.90, 0.50, 0.70, 1.55, 1.80},   {"Tricyclist", 2.4, 3.0, 1.05, 1.40, 1.45, 1.90},
    {"Motorcyclist", 1.8, 2.15, 0.70, 0.90, 1.45, 1.70}, {"Barrowlist", 1.3, 1.9, 0.60, 0.90, 1.10, 1.70},
    {"Pedestrian", 0.40, 0.65, 0.45, 0.70, 1.50, 1.85},
};

const SizeRange& size_of(const std::string& t) {
    for (const SizeRange& s : kSizes)
        if (t == s.type) return s;
    return kSizes[0];
}

const float kCarColours[][3] = {{235, 235, 232}, {190, 192, 195}, {30, 32, 36},  {150, 20, 25}, {30, 60, 130},
                                {110, 112, 116}, {200, 170, 120}, {60, 90, 60}, {225, 225, 210}, {20, 90, 160}};

Material body_colour(Rng& rng) {
    const float* c = kCarColours[rng.below(10)];
    float k = (float)rng.range(0.9, 1.08);
    return mat(c[0] * k, c[1] * k, c[2] * k, kTexPlain, false, (uint32_t)rng.next());
}

void wheels(Mesh& m, const Pose& p, double l, double w, double r, int axles) {
    Material tyre = mat(25, 25, 27);
    for (int a = 0; a < axles; ++a) {
        double x = axles == 2 ? (a == 0 ? l * 0.32 : -l * 0.32) : (a == 0 ? l * 0.36 : -l * 0.25 + a * 1.3 - 1.3);
        for (int s = -1; s <= 1; s += 2) add_prism(m, p, {x, s * (w / 2 - 0.12), r}, 1, r, r, 0.12, 8, tyre);
    }
}

void lights(Mesh& m, const Pose& p, double l, double w, double z0, double z1) {
    Material head = mat(255, 250, 225, kTexPlain, true), tail = mat(230, 30, 25, kTexPlain, true);
    for (int s = -1; s <= 1; s += 2) {
        add_box(m, p, l / 2 - 0.02, l / 2 + 0.01, s * w * 0.28 - 0.17, s * w * 0.28 + 0.17, z0, z1, head);
        add_box(m, p, -l / 2 - 0.01, -l / 2 + 0.02, s * w * 0.36 - 0.12, s * w * 0.36 + 0.12, z0 + 0.05, z1 + 0.05,
                tail);
    }
}

void person(Mesh& m, const Pose& p, double x, double h, double w, Rng& rng, bool seated) {
    const float skin[][3] = {{225, 185, 150}, {190, 140, 105}, {120, 85, 60}};
    const float* sk = skin[rng.below(3)];
    Material shirt = mat((float)rng.range(30, 220), (float)rng.range(30, 200), (float)rng.range(30, 200), kTexCloth,
                         false, (uint32_t)rng.next());
    Material pants = mat((float)rng.range(20, 90), (float)rng.range(20, 90), (float)rng.range(30, 110), kTexCloth,
                         false, (uint32_t)rng.next());
    Material hair = mat(30, 25, 20);
    double hw = std::min(0.22, w * 0.4);
    if (!seated) {
        add_box(m, p, x - 0.09, x + 0.09, -hw * 0.8, -0.02, 0, 0.47 * h, pants);
        add_box(m, p, x - 0.09, x + 0.09, 0.02, hw * 0.8, 0, 0.47 * h, pants);
    } else {
        add_box(m, p, x - 0.05, x + 0.35, -hw * 0.7, hw * 0.7, 0.45 * h, 0.53 * h, pants);
    }
    add_frustum(m, p, x - 0.12, x + 0.12, -hw, hw, 0.47 * h, x - 0.11, x + 0.11, -hw * 1.05, hw * 1.05, 0.82 * h, shirt);
    add_box(m, p, x - 0.06, x + 0.06, -hw * 1.25, -hw * 1.02, 0.5 * h, 0.8 * h, shirt);  // arms
    add_box(m, p, x - 0.06, x + 0.06, hw * 1.02, hw * 1.25, 0.5 * h, 0.8 * h, shirt);
    double hr = std::min(0.11, 0.065 * h);
    add_prism(m, p, {x, 0, 0.82 * h + 0.02 + hr * 0.9}, 2, hr * 0.85, hr, hr * 0.9, 8,
              mat(sk[0], sk[1], sk[2], kTexPlain, false, (uint32_t)rng.next()));
    add_box(m, p, x - hr * 0.9, x + hr * 0.5, -hr * 0.85, hr * 0.85, h - 0.05, h, hair);
}

}  // namespace

std::array<V3, 8> box_corners(const DynObject& o) {
    Pose p{o.x, o.y, 0, o.yaw};
    const double sx[4] = {1, 1, -1, -1}, sy[4] = {1, -1, -1, 1};
    std::array<V3, 8> c;
    for (int i = 0; i < 8; ++i) c[i] = p.apply({sx[i % 4] * o.l / 2, sy[i % 4] * o.w / 2, i < 4 ? 0.0 : o.h});
    return c;
}

void build_mesh(DynObject& o, Rng& rng) {
    Mesh& m = o.mesh;
    m.clear();
    Pose p{o.x, o.y, 0, o.yaw};
    const double l = o.l, w = o.w, h = o.h;
    Material glass = mat(45, 55, 68, kTexGlass, false, (uint32_t)rng.next());
    if (o.type == "Car") {
        Material body = body_colour(rng);
        double r = 0.32, zb = 0.12, zm = h * 0.56;
        add_frustum(m, p, -l / 2, l / 2, -w / 2, w / 2, zb, -l / 2 + 0.05, l / 2 - 0.08, -w / 2, w / 2, zm, body);
        double cx0 = -l / 2 + l * 0.12, cx1 = l / 2 - l * 0.3;
        add_frustum(m, p, cx0, cx1, -w / 2 + 0.06, w / 2 - 0.06, zm, cx0 + l * 0.1, cx1 - l * 0.14, -w / 2 + 0.14,
                    w / 2 - 0.14, h, glass);
        add_box(m, p, cx0 + l * 0.11, cx1 - l * 0.15, -w / 2 + 0.15, w / 2 - 0.15, h - 0.05, h, body);  // roof
        wheels(m, p, l, w, r, 2);
        lights(m, p, l, w, zm - 0.2, zm - 0.08);
    } else if (o.type == "Van") {
        Material body = body_colour(rng);
        add_box(m, p, -l / 2, l / 2 - 0.9, -w / 2, w / 2, 0.15, h, body);
        add_frustum(m, p, l / 2 - 0.9, l / 2, -w / 2, w / 2, 0.15, l / 2 - 0.9, l / 2 - 0.35, -w / 2, w / 2, h * 0.92,
                    body);
        add_box(m, p, l / 2 - 0.85, l / 2 - 0.5, -w / 2 - 0.01, w / 2 + 0.01, h * 0.6, h * 0.88, glass);
        add_box(m, p, -l / 2 + 0.4, l / 2 - 1.1, -w / 2 - 0.01, w / 2 + 0.01, h * 0.62, h * 0.86, glass);
        wheels(m, p, l, w, 0.34, 2);
        lights(m, p, l, w, 0.7, 0.82);
    } else if (o.type == "Truck") {
        Material cab = body_colour(rng);
        const float cargo_c[][3] = {{200, 200, 195}, {60, 90, 150}, {160, 60, 40}, {90, 110, 80}};
        const float* cc = cargo_c[rng.below(4)];
        double cabl = 2.0;
        add_box(m, p, l / 2 - cabl, l / 2, -w / 2 + 0.05, w / 2 - 0.05, 0.45, h * 0.82, cab);
        add_box(m, p, l / 2 - 0.1, l / 2 + 0.01, -w / 2 + 0.2, w / 2 - 0.2, h * 0.5, h * 0.78, glass);
        add_box(m, p, -l / 2, l / 2 - cabl - 0.15, -w / 2, w / 2, 0.9, h, mat(cc[0], cc[1], cc[2], kTexPlain, false, 5));
        add_box(m, p, -l / 2, l / 2, -0.4, 0.4, 0.45, 0.9, mat(40, 40, 42));  // chassis
        wheels(m, p, l, w, 0.48, 2);
        lights(m, p, l, w, 0.6, 0.75);
    } else if (o.type == "Bus") {
        const float bc[][3] = {{40, 120, 200}, {210, 60, 50}, {230, 230, 225}, {60, 160, 90}};
        const float* c = bc[rng.below(4)];
        Material body = mat(c[0], c[1], c[2], kTexPlain, false, (uint32_t)rng.next());
        add_box(m, p, -l / 2, l / 2, -w / 2, w / 2, 0.3, h, body);
        add_box(m, p, -l / 2 + 0.4, l / 2 + 0.01, -w / 2 - 0.01, w / 2 + 0.01, h * 0.48, h * 0.85, glass);
        wheels(m, p, l, w, 0.5, 2);
        lights(m, p, l, w, 0.55, 0.7);
    } else if (o.type == "Cyclist" || o.type == "Motorcyclist") {
        bool moto = o.type == "Motorcyclist";
        double r = moto ? 0.3 : 0.34;
        Material tyre = mat(25, 25, 27), frame = body_colour(rng);
        for (int s = -1; s <= 1; s += 2)
            add_prism(m, p, {s * (l / 2 - r), 0, r}, 1, r, r, moto ? 0.07 : 0.025, 8, tyre);
        if (moto)
            add_frustum(m, p, -l * 0.3, l * 0.32, -w * 0.22, w * 0.22, r * 0.8, -l * 0.2, l * 0.22, -w * 0.18, w * 0.18,
                        r * 2.2, frame);
        else
            add_box(m, p, -l * 0.28, l * 0.28, -0.03, 0.03, r, r * 2.1, frame);
        person(m, p, -l * 0.08, h, w, rng, true);
        if (moto) lights(m, p, l * 0.7, w * 0.5, r * 2.0, r * 2.3);
    } else if (o.type == "Tricyclist") {
        Material tyre = mat(25, 25, 27), box = body_colour(rng);
        add_prism(m, p, {l / 2 - 0.3, 0, 0.3}, 1, 0.3, 0.3, 0.05, 8, tyre);
        for (int s = -1; s <= 1; s += 2) add_prism(m, p, {-l * 0.3, s * (w / 2 - 0.06), 0.3}, 1, 0.3, 0.3, 0.06, 8, tyre);
        add_box(m, p, -l / 2, -l * 0.02, -w / 2, w / 2, 0.45, std::min(h * 0.7, 1.3), box);
        add_box(m, p, -0.1, l / 2 - 0.3, -0.05, 0.05, 0.3, 0.75, box);
        person(m, p, l * 0.12, h, std::min(w, 0.6), rng, true);
    } else if (o.type == "Barrowlist") {
        Material cart = body_colour(rng), tyre = mat(25, 25, 27);
        double cl = l - 0.45;
        add_box(m, p, l / 2 - cl, l / 2, -w / 2, w / 2, 0.35, std::min(0.95, h * 0.6), cart);
        for (int s = -1; s <= 1; s += 2) add_prism(m, p, {l / 2 - cl * 0.5, s * (w / 2 - 0.05), 0.18}, 1, 0.18, 0.18, 0.04, 8, tyre);
        person(m, p, -l / 2 + 0.2, h, std::min(w, 0.55), rng, false);
    } else {  // Pedestrian
        person(m, p, 0, h, w, rng, false);
    }
}

namespace {

bool visible_enough(const CameraScene& S, const DynObject& o) {
    auto c = box_corners(o);
    for (const V3& p : c)
        if (S.cam.to_cam(p).z < 1.0) return false;
    V3 ctr = S.cam.to_cam({o.x, o.y, o.h / 2});
    if (ctr.z > 140) return false;
    double u = S.cam.fx * ctr.x / ctr.z + S.cam.cx, v = S.cam.fy * ctr.y / ctr.z + S.cam.cy;
    return u > -0.12 * S.cam.W && u < 1.12 * S.cam.W && v > -0.12 * S.cam.H && v < 1.12 * S.cam.H;
}

bool collides(const std::vector<DynObject>& objs, const CameraScene& S, const DynObject& o) {
    Footprint f{o.x, o.y, o.l + 0.6, o.w + 0.6, o.yaw};
    for (const DynObject& e : objs) {
        Footprint g{e.x, e.y, e.l + 0.6, e.w + 0.6, e.yaw};
        if (std::hypot(e.x - o.x, e.y - o.y) > (o.l + e.l) / 2 + 2) continue;
        if (eval::bev_intersection(f.bev(), g.bev()) > 0) return true;
    }
    for (const Footprint& g : S.obstacles) {
        if (std::fabs(g.x - o.x) > (g.l + o.l) / 2 + 2 || std::fabs(g.y - o.y) > (g.w + o.l) / 2 + 2) continue;
        if (eval::bev_intersection(f.bev(), g.bev()) > 0) return true;
    }
    return false;
}

void draw_size(DynObject& o, Rng& rng) {
    const SizeRange& s = size_of(o.type);
    o.l = rng.range(s.l0, s.l1);
    o.w = rng.range(s.w0, s.w1);
    o.h = rng.range(s.h0, s.h1);
}

double wrap(double a) {
    while (a > kPi) a -= 2 * kPi;
    while (a <= -kPi) a += 2 * kPi;
    return a;
}

}  // namespace

std::vector<DynObject> parked_objects(const CameraScene& S) {
    std::vector<DynObject> out;
    for (const CameraScene::Parked& p : S.parked) {
        DynObject o;
        o.type = p.type;
        o.x = p.x, o.y = p.y, o.yaw = p.yaw, o.l = p.l, o.w = p.w, o.h = p.h;
        Rng prng(p.seed);
        build_mesh(o, prng);
        out.push_back(std::move(o));
    }
    return out;
}

std::vector<DynObject> sample_objects(const CameraScene& S, Rng& rng) {
    const RoadLayout& R = S.road;
    std::vector<DynObject> out = parked_objects(S);  // first, so moving objects avoid them
    const double x_lo = S.cam.pos.x - 5, x_hi = S.cam.pos.x + 130;
    int n_veh = 3 + rng.below(16), n_cyc = rng.below(6), n_ped = 1 + rng.below(10);
    static const char* veh_t[] = {"Car", "Van", "Truck", "Bus"};
    static const double veh_w[] = {0.66, 0.13, 0.13, 0.08};
    static const char* cyc_t[] = {"Cyclist", "Motorcyclist", "Tricyclist", "Barrowlist"};
    static const double cyc_w[] = {0.42, 0.3, 0.18, 0.1};
    auto place = [&](DynObject o, int kind) {
        for (int attempt = 0; attempt < 25; ++attempt) {
            bool cross_road = R.cross && rng.chance(0.25);
            int dir = rng.chance(0.5) ? 1 : -1;  // +1: travels +x (main) / +y (cross)
            double along, across, heading;
            if (kind == 2 && !rng.chance(0.3)) {  // pedestrians on sidewalks
                double hw = cross_road ? R.cross_hw() : R.main_hw();
                across = (rng.chance(0.5) ? 1 : -1) * (hw + rng.range(0.5, R.walk_w - 0.4));
                heading = rng.chance(0.8) ? (dir > 0 ? 0 : kPi) + rng.normal(0, 0.15) : rng.range(-kPi, kPi);
            } else if (kind == 2) {  // pedestrians on a crosswalk, walking across
                cross_road = false;
                double hw = R.main_hw();
                across = rng.range(-hw + 0.5, hw - 0.5);
                heading = (dir > 0 ? kPi / 2 : -kPi / 2) + rng.normal(0, 0.15);
            } else {
                int lanes = cross_road ? R.cross_lanes : R.main_lanes;
                int lane = kind == 1 ? lanes - 1 : rng.below(lanes);
                double c = R.median / 2 + (lane + 0.5) * R.lane_w;
                if (kind == 1) c += R.lane_w * 0.25;
                // Right-hand traffic: travelling +x uses the -y half of the main road.
                across = (cross_road ? dir : -dir) * (c + rng.normal(0, 0.25));
                heading = (dir > 0 ? 0 : kPi) + rng.normal(0, 0.03);
                if (o.type == "Barrowlist") {
                    double hw = cross_road ? R.cross_hw() : R.main_hw();
                    across = (rng.chance(0.5) ? 1 : -1) * (hw + rng.range(0.6, R.walk_w - 0.6));
                }
            }
            if (kind == 2 && across == across && std::fabs(across) < R.main_hw() && !cross_road) {
                along = R.cross ? R.cross_x + (rng.chance(0.5) ? 1 : -1) * (R.cross_hw() + rng.range(1.8, 5.2))
                                : R.midblock_x + rng.range(-1.7, 1.7);
            } else if (cross_road) {
                along = R.main_y + rng.range(-60, 60);
            } else {
                along = rng.range(x_lo, x_hi);
            }
            if (cross_road) {
                o.x = R.cross_x + across;
                o.y = along;
                heading += kPi / 2;
            } else {
                o.x = along;
                o.y = R.main_y + across;
            }
            if (kind != 2 && R.cross && R.on_main(o.x, o.y) && R.on_cross(o.x, o.y) && rng.chance(0.5))
                heading += rng.range(-0.7, 0.7);  // turning inside the intersection
            o.yaw = wrap(heading);
            if (!visible_enough(S, o) || collides(out, S, o)) continue;
            build_mesh(o, rng);
            out.push_back(std::move(o));
            return;
        }
    };
    for (int i = 0; i < n_veh; ++i) {
        DynObject o;
        o.type = veh_t[rng.weighted(veh_w, 4)];
        draw_size(o, rng);
        place(std::move(o), 0);
    }
    for (int i = 0; i < n_cyc; ++i) {
        DynObject o;
        o.type = cyc_t[rng.weighted(cyc_w, 4)];
        draw_size(o, rng);
        place(std::move(o), 1);
    }
    for (int i = 0; i < n_ped; ++i) {
        DynObject o;
        o.type = "Pedestrian";
        draw_size(o, rng);
        place(std::move(o), 2);
    }
    return out;
}

}  // namespace p3d::synth
