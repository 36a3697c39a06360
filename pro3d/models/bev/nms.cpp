#include "pro3d/models/bev/nms.h"

#include <algorithm>
#include <numeric>

namespace p3d {

// Keeps a float32 value opaque to the optimiser, so dx*dx + dy*dy is rounded per operation like
// the numba reference (no fused multiply-add contraction).
static inline float opaque(float v) {
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
    asm volatile("" : "+x"(v));
#endif
    return v;
}

static inline bool within(const float* x, const float* y, int i, int j, float thresh) {
    const float dx = x[i] - x[j], dy = y[i] - y[j];
    const float d = opaque(dx * dx) + opaque(dy * dy);
    return (double)d <= (double)thresh;  // numba compares the float32 distance with a float64 threshold
}

void circle_nms(const float* x, const float* y, const float* score, int n, float thresh, int post_max,
                std::vector<int32_t>& order, std::vector<uint8_t>& suppressed, std::vector<int32_t>& keep) {
    order.resize(n);
    suppressed.assign(n, 0);
    keep.clear();
    std::iota(order.begin(), order.end(), 0);
    // descending score, ties by index: a total order, so std::sort (no temporary buffer, unlike
    // stable_sort) gives the deterministic result
    std::sort(order.begin(), order.end(),
              [&](int32_t a, int32_t b) { return score[a] > score[b] || (score[a] == score[b] && a < b); });
    for (int oi = 0; oi < n; ++oi) {
        const int i = order[oi];
        if (suppressed[i]) continue;
        keep.push_back(i);
        if ((int)keep.size() >= post_max) break;  // later keeps would be cut by keep[:post_max]
        for (int oj = oi + 1; oj < n; ++oj) {
            const int j = order[oj];
            if (!suppressed[j] && within(x, y, i, j, thresh)) suppressed[j] = 1;
        }
    }
}

std::vector<int32_t> circle_nms_ref(const float* x, const float* y, const float* score, int n, float thresh,
                                    int post_max) {
    std::vector<char> alive(n, 1);
    std::vector<int32_t> keep;
    while (true) {
        int best = -1;
        for (int i = 0; i < n; ++i)
            if (alive[i] && (best < 0 || score[i] > score[best])) best = i;
        if (best < 0) break;
        keep.push_back(best);
        alive[best] = 0;
        for (int j = 0; j < n; ++j)
            if (alive[j] && within(x, y, best, j, thresh)) alive[j] = 0;
    }
    if ((int)keep.size() > post_max) keep.resize(post_max);
    return keep;
}

}  // namespace p3d
