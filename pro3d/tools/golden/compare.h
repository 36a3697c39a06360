#pragma once
// Comparison of an engine output with a golden tensor: max-abs, max-rel, NMSE and the first
// mismatching indices (llm.c's check_tensor, reported the ggml way).
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/tensor.h"

namespace p3d {

struct Tolerance {
    double atol = 1e-4;   // element passes if |a - e| <= atol + rtol * |e|
    double rtol = 1e-4;
    double nmse = 1e-7;   // sum (a-e)^2 / max(sum e^2, tiny) must be <= nmse
    // mode "tensor": elementwise. mode "rows": the tensor is a set of rows (e.g. detections
    // [K, D]); rows are matched regardless of order, each column within row_atol[c] (or atol).
    std::string mode = "tensor";
    std::vector<double> row_atol;
    static Tolerance from_json(const nlohmann::json& j, const Tolerance& base);
};

struct CompareResult {
    std::string name;
    double max_abs = 0, max_rel = 0, nmse = 0;
    int64_t mismatches = 0;
    bool pass = false;
    std::string detail;  // first mismatches, or the reason for a failure (shape, NaN, ...)
};

CompareResult compare_tensors(const std::string& name, const Tensor& actual, const Tensor& expected,
                              const Tolerance& tol);

}  // namespace p3d
