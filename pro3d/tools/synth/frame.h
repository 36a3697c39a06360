#pragma once
// Rendering of one SynRoad frame over its camera's background, with per-object measurement of
// truncation and occlusion from an object-id buffer, the DAIR labels, and sensor effects.
#include <cstdint>
#include <vector>

#include "pro3d/models/data/labels.h"
#include "pro3d/tools/synth/objects.h"

// Same rounding for any -march: no fused multiply-add in SynRoad code (docs/synroad.md).
#pragma GCC push_options
#pragma GCC optimize("fp-contract=off")

namespace p3d::synth {

// Reusable per-thread buffers (sized on first use, never shrunk).
struct FrameBuffers {
    std::vector<uint8_t> bgr;     // [H, W, 3]
    std::vector<float> depth;     // [H, W]
    std::vector<uint16_t> id;     // [H, W]: 0 background/static, k + 1 = object k
    std::vector<uint8_t> shadow;  // [H, W]
    std::vector<uint8_t> mask;    // silhouette scratch
    std::vector<uint8_t> tmp;     // blur scratch
};

struct ObjectStats {
    long total = 0;     // silhouette pixels, inside or outside the image
    long in_image = 0;  // of those, inside the image
    long visible = 0;   // pixels of the id buffer that show the object
    int bbox[4] = {0, 0, 0, 0};  // in-image silhouette bbox x0 y0 x1 y1 (x1, y1 exclusive)
    bool out_left_right = false, out_top_bottom = false;
};

struct FrameRender {
    bool night = false;
    std::vector<DynObject> objects;
    std::vector<ObjectStats> stats;
    std::vector<DairObject> labels;  // objects with >= kMinVisible visible pixels
    std::vector<int> label_object;   // index into objects of each label
};

constexpr long kMinVisible = 12;
// occluded_state from the visible fraction of the in-image silhouette (docs/synroad.md).
int occlusion_state(long visible, long in_image);
// truncated_state: 0 inside, 1 cut by the left/right border, 2 by the top/bottom only.
int truncation_state(const ObjectStats& s);

// Renders the clean frame (no sensor effects) into fb.bgr / fb.id and measures the objects.
FrameRender render_frame(const CameraScene& S, uint64_t frame_seed, bool night, FrameBuffers& fb);
// The same for a given object list (render_frame = sample_objects + this). With
// parked_objects(S) it renders the camera's static scene: background plus parked vehicles.
FrameRender render_objects(const CameraScene& S, std::vector<DynObject> objects, bool night, FrameBuffers& fb);
// Counts the silhouette of object `k` of `r` rendered alone (for tests and measurement).
ObjectStats silhouette_stats(const CameraScene& S, const DynObject& o, FrameBuffers& fb);
// Blur, sensor noise (stronger at night); deterministic in `seed`.
void sensor_effects(const CameraScene& S, uint64_t seed, bool night, FrameBuffers& fb);

}  // namespace p3d::synth

#pragma GCC pop_options
