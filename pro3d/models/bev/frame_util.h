#pragma once
// Small helpers shared by the frame pipelines (pro3d/models/bev/detector.cpp,
// pro3d/models/pro3d/detector.cpp).
#include <chrono>
#include <string>

#include <nlohmann/json.hpp>

#include "engine/check.h"
#include "weights_io/json_depth.h"
#include "weights_io/tensor_file.h"

namespace p3d {

inline double ms_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// A JSON metadata entry of a weights file ({} when absent); InputError naming the file if invalid.
inline nlohmann::json meta_json(const TensorFile& f, const std::string& key) {
    auto it = f.metadata().find(key);
    if (it == f.metadata().end()) return nlohmann::json::object();
    try {
        check_json_depth(it->second, f.path() + ": metadata '" + key + "'");
        return nlohmann::json::parse(it->second);
    } catch (const nlohmann::json::exception&) {
        throw_input(f.path(), ": metadata '", key, "' is not valid JSON");
    }
}

}  // namespace p3d
