#pragma once
// Dynamic SynRoad objects: DAIR-V2X-I classes with realistic sizes, placed on lanes, sidewalks
// and crosswalks with plausible headings, no two footprints overlapping, and their meshes.
#include <string>
#include <vector>

#include "pro3d/tools/synth/rng.h"
#include "pro3d/tools/synth/scene.h"

// Same rounding for any -march: no fused multiply-add in SynRoad code (docs/synroad.md).
#pragma GCC push_options
#pragma GCC optimize("fp-contract=off")

namespace p3d::synth {

struct DynObject {
    std::string type;           // DAIR type: Car, Van, Truck, Bus, Cyclist, Tricyclist, Motorcyclist,
                                // Barrowlist, Pedestrian
    double x = 0, y = 0, yaw = 0;  // bottom centre on the ground (z = 0), LiDAR frame
    double l = 0, w = 0, h = 0;    // metres; l along yaw
    Mesh mesh;
};

// The 8 box corners (LiDAR frame): bottom 0-3 then top 4-7, corner 0 = (+l/2, +w/2).
std::array<V3, 8> box_corners(const DynObject& o);
// Builds o.mesh from type, size and pose (colours drawn from `rng`).
void build_mesh(DynObject& o, Rng& rng);
// The camera's parked vehicles (the same in every frame).
std::vector<DynObject> parked_objects(const CameraScene& S);
// Samples the objects of one frame (the parked vehicles first).
std::vector<DynObject> sample_objects(const CameraScene& S, Rng& rng);

}  // namespace p3d::synth

#pragma GCC pop_options
