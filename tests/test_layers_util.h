#pragma once
// Helpers shared by the layers tests: seeded random tensors, a temporary weights file, and an
// element-wise closeness check that prints the first mismatch.
#include <catch.hpp>

#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <unistd.h>

#include "engine/tensor.h"
#include "weights_io/tensor_file.h"

namespace p3d::test {

inline Tensor rand_tensor(const Shape& s, uint32_t seed, float lo = -1.f, float hi = 1.f) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(lo, hi);
    Tensor t = Tensor::empty(s);
    for (int64_t i = 0; i < t.numel(); ++i) t.data()[i] = u(rng);
    return t;
}

// Writes the tensors to a unique temp file and returns its path (removed by the caller).
inline std::string temp_path(const std::string& tag) {
    return "/tmp/p3d_layers_" + tag + "_" + std::to_string(::getpid()) + ".safetensors";
}

inline bool all_close(const float* a, const float* e, int64_t n, double atol, double rtol, const char* what = "") {
    for (int64_t i = 0; i < n; ++i) {
        double d = std::fabs((double)a[i] - (double)e[i]);
        if (!(d <= atol + rtol * std::fabs((double)e[i]))) {
            UNSCOPED_INFO(what << ": first mismatch at " << i << ": got " << a[i] << " expected " << e[i]);
            return false;
        }
    }
    return true;
}
inline bool bit_equal(const float* a, const float* e, int64_t n, const char* what = "") {
    for (int64_t i = 0; i < n; ++i)
        if (std::memcmp(&a[i], &e[i], sizeof(float)) != 0) {
            UNSCOPED_INFO(what << ": first difference at " << i << ": got " << a[i] << " expected " << e[i]);
            return false;
        }
    return true;
}

}  // namespace p3d::test
