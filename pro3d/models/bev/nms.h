#pragma once
// Circle NMS (mmdet3d circle_nms, numba): order by descending score, keep a box and suppress every
// later box whose SQUARED centre distance to it is <= thresh (float32), return at most post_max
// kept indices in keep order. No allocation when the scratch vectors have capacity.
#include <cstdint>
#include <vector>

namespace p3d {

void circle_nms(const float* x, const float* y, const float* score, int n, float thresh, int post_max,
                std::vector<int32_t>& order, std::vector<uint8_t>& suppressed, std::vector<int32_t>& keep);

// Naive twin: O(n^2) with a fresh scan for the best remaining box each round.
std::vector<int32_t> circle_nms_ref(const float* x, const float* y, const float* score, int n, float thresh,
                                    int post_max);

}  // namespace p3d
