#pragma once
// Fused activations of kernel epilogues.
namespace p3d {
enum class Act { none, relu };
inline float apply_act(float v, Act a) { return a == Act::relu ? (v > 0.f ? v : 0.f) : v; }
}  // namespace p3d
