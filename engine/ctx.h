#pragma once
// Ctx: what one inference needs besides weights: the memory pool, the numeric mode and the
// per-stage profiler. One Ctx per model instance, reused frame after frame.
#include "engine/arena.h"
#include "engine/profiler.h"

namespace p3d {

struct Ctx {
    Arena arena;
    Profiler prof;
    // exact = true disables approximate-but-faster algorithms (Winograd convolution), so every
    // conv sums its products in the direct order. CLI: --exact.
    bool exact = false;
};

}  // namespace p3d
