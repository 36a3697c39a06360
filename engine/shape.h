#pragma once
// Shape: up to 6 dims in PyTorch order (N, C, H, W, ...), innermost last.
#include <cstdint>
#include <initializer_list>
#include <string>

#include "engine/check.h"

namespace p3d {

struct Shape {
    static constexpr int kMaxDims = 6;
    int nd = 0;
    int64_t d[kMaxDims] = {0, 0, 0, 0, 0, 0};

    Shape() = default;
    Shape(std::initializer_list<int64_t> dims) {
        P3D_CHECK((int)dims.size() <= kMaxDims, "at most 6 dims");
        for (int64_t v : dims) {
            P3D_CHECK(v >= 0, "negative dim");
            d[nd++] = v;
        }
    }
    template <class It>
    static Shape from(It b, It e) {
        Shape s;
        for (; b != e; ++b) {
            P3D_CHECK(s.nd < kMaxDims, "at most 6 dims");
            P3D_CHECK(*b >= 0, "negative dim");
            s.d[s.nd++] = (int64_t)*b;
        }
        return s;
    }
    int64_t numel() const {
        int64_t n = 1;
        for (int i = 0; i < nd; ++i) n *= d[i];
        return n;
    }
    // Negative index counts from the end, as in PyTorch.
    int64_t operator[](int i) const {
        if (i < 0) i += nd;
        P3D_CHECK(i >= 0 && i < nd, "dim index ", i, " out of range for ", to_string());
        return d[i];
    }
    bool operator==(const Shape& o) const {
        if (nd != o.nd) return false;
        for (int i = 0; i < nd; ++i)
            if (d[i] != o.d[i]) return false;
        return true;
    }
    bool operator!=(const Shape& o) const { return !(*this == o); }
    std::string to_string() const {
        std::string s = "[";
        for (int i = 0; i < nd; ++i) s += (i ? ", " : "") + std::to_string(d[i]);
        return s + "]";
    }
};

}  // namespace p3d
