#pragma once
// Small real networks with random weights, for the engine-wide properties (no allocation after
// the first frame, bit-identical results for any thread count).
#include <cstdint>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "engine/ctx.h"
#include "layers/conv.h"
#include "weights_io/tensor_file.h"
#include "weights_io/weight_store.h"

namespace p3d::testing {

inline std::vector<float> random_floats(size_t n, uint32_t seed, float scale = 0.2f) {
    std::mt19937 rng(seed);
    std::vector<float> v(n);
    for (auto& x : v) x = ((float)(rng() >> 8) / 16777216.f * 2.f - 1.f) * scale;
    return v;
}

// A conv stack touching each conv path: 3x3 stem (stride 2, BN), 1x1, grouped and dilated 3x3,
// a residual + ReLU epilogue.
struct ConvStack {
    Conv2d c1, c2, c3, c4;
    void build(const std::string& path) {
        TensorWriter w;
        std::vector<std::vector<float>> keep;
        auto add = [&](const std::string& n, std::vector<int64_t> s, uint32_t seed, float scale = 0.2f, float bias = 0.f) {
            int64_t k = 1;
            for (auto d : s) k *= d;
            keep.push_back(random_floats((size_t)k, seed, scale));
            for (auto& v : keep.back()) v += bias;
            w.add_f32(n, s, keep.back().data());
        };
        add("c1.weight", {16, 3, 3, 3}, 1);
        add("bn1.weight", {16}, 2, 0.1f, 1.f);
        add("bn1.bias", {16}, 3);
        add("bn1.running_mean", {16}, 4);
        add("bn1.running_var", {16}, 5, 0.1f, 1.f);
        add("c2.weight", {24, 16, 1, 1}, 6);
        add("c2.bias", {24}, 7);
        add("c3.weight", {24, 6, 3, 3}, 8);
        add("c4.weight", {24, 24, 3, 3}, 9);
        w.save(path);
        TensorFile f = TensorFile::open(path);
        WeightStore ws(f);
        c1.load(ws, "c1", {3, 16, 3, 3, 2, 2, 1, 1, 1, 1, 1}, false, {"bn1", 1e-5f}, Act::relu);
        c2.load(ws, "c2", {16, 24, 1, 1, 1, 1, 0, 0, 1, 1, 1}, true, {}, Act::relu);
        c3.load(ws, "c3", {24, 24, 3, 3, 1, 1, 2, 2, 2, 2, 4}, false, {}, Act::none);
        c4.load(ws, "c4", {24, 24, 3, 3, 1, 1, 1, 1, 1, 1, 1}, false, {}, Act::relu);
        ws.check_all_used();
    }
    Tensor forward(const Tensor& x, Ctx& ctx) const {
        Tensor a = c1.forward(x, ctx);
        Tensor b = c2.forward(a, ctx);
        Tensor c = c3.forward(b, ctx);
        return c4.forward(c, ctx, &b);
    }
};

inline std::string temp_path(const std::string& name) {
    return (std::filesystem::temp_directory_path() / (name + "_" + std::to_string(::getpid()))).string();
}

}  // namespace p3d::testing
