#pragma once
// A SynRoad camera and its fixed scene: pose, intrinsics, road layout (lanes, markings,
// crosswalks, sidewalks), static clutter (buildings, lamps, trees, poles, bins, barriers) with
// sun shadows, and the rendered empty background (day and night) that every frame starts from.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "pro3d/tools/eval/iou.h"
#include "pro3d/tools/synth/raster.h"

// Same rounding for any -march: no fused multiply-add in SynRoad code (docs/synroad.md).
#pragma GCC push_options
#pragma GCC optimize("fp-contract=off")

namespace p3d::synth {

struct RoadLayout {
    double main_y = 0;       // centre line of the main road (runs along +x)
    int main_lanes = 2;      // per direction
    double lane_w = 3.5, median = 0.6, walk_w = 3.5;
    bool cross = false;      // a crossing road along y at x = cross_x
    double cross_x = 50;
    int cross_lanes = 2;
    double midblock_x = 30;  // crosswalk position when there is no crossing road
    int ground_kind = 0;     // 0 grass, 1 dirt, 2 paved plaza
    double main_hw() const { return main_lanes * lane_w + median / 2; }
    double cross_hw() const { return cross_lanes * lane_w + median / 2; }
    bool on_main(double x, double y) const { return std::fabs(y - main_y) <= main_hw(); }
    bool on_cross(double x, double y) const { return cross && std::fabs(x - cross_x) <= cross_hw(); }
    bool on_road(double x, double y) const { return on_main(x, y) || on_cross(x, y); }
    bool on_sidewalk(double x, double y) const;
};

struct Light {
    V3 pos;
    float rgb[3];
    double radius;  // falloff distance (m)
};

struct Lighting {
    bool night = false;
    V3 sun{0, 0, 1};    // towards the sun, unit
    float ambient[3], sun_rgb[3], haze[3];
    std::vector<Light> lights;  // night point lights (the scene's lamps, by value: scenes are moved)
};

// A BEV rectangle in the LiDAR x-y plane (l along yaw) for collision tests.
struct Footprint {
    double x, y, l, w, yaw;
    eval::BevBox bev() const { return {x, y, l, w, -yaw}; }
};

struct CameraScene {
    int index = 0;
    SynCam cam;
    double height = 0, pitch = 0, roll = 0, yaw = 0;  // pose parameters (m, rad)
    RoadLayout road;
    Mesh statics;                                     // all static clutter
    std::vector<std::vector<double>> shadow_hulls;    // static shadows on the ground (x, y pairs)
    std::vector<std::array<double, 4>> hull_bounds;   // x0 y0 x1 y1 of each hull
    std::vector<Footprint> obstacles;                 // static footprints
    std::vector<Light> lamps;
    // Vehicles parked at the kerb: the same in every frame of this camera and labelled, but not
    // part of the empty background images.
    struct Parked {
        const char* type;
        double x, y, yaw, l, w, h;
        uint64_t seed;  // mesh colours
    };
    std::vector<Parked> parked;
    Lighting day, night;
    // Background buffers [H, W]: BGR colour per variant, camera depth (inf = sky), ground flag.
    std::vector<uint8_t> bg_day, bg_night, bg_ground;
    std::vector<float> bg_depth;
};

// Builds camera `index` of a dataset seeded with `seed` at image size W x H and renders its
// background. Deterministic.
CameraScene make_camera_scene(uint64_t seed, int index, int W, int H);
// (Re)renders S's background buffers (bg_day, bg_night, bg_ground, bg_depth) from S.cam.
void render_background(CameraScene& S, uint64_t seed);
// The same scene seen by a camera turned by `tilt_deg` about its own x axis (positive = looks
// further down; mast sag, wind, a knock), its background re-rendered: for drift tests.
CameraScene drifted_scene(const CameraScene& base, uint64_t seed, double tilt_deg);

// Colour of a lit triangle before texture (per triangle: centroid lighting + distance haze).
void shade_base(const Tri& t, const Lighting& L, const SynCam& cam, float out[3]);
// Final pixel colour (BGR bytes) of a triangle fragment with its texture at (u, v).
void shade_pixel(const Tri& t, const float base[3], float u, float v, bool night, uint8_t* bgr);

// Convex hull (x, y pairs, counter-clockwise) of points; used for shadows.
std::vector<double> convex_hull(std::vector<std::array<double, 2>> pts);
bool in_hull(const std::vector<double>& hull, double x, double y);

}  // namespace p3d::synth

#pragma GCC pop_options
