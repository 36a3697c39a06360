#pragma once
// WeightStore: the model's view of a TensorFile at load time. Layers pull their weights by name
// with the shape they expect; afterwards check_all_used() reports file tensors nobody asked for
// (exporter drift). Both directions throw InputError naming the file and the tensor.
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/pack_options.h"
#include "weights_io/tensor_file.h"

namespace p3d {

class WeightStore {
  public:
    // Tensors whose names start with one of `ignore_prefixes` are neither served nor reported
    // unused (goldens keep their inputs under "in/" and expected outputs under "out/").
    explicit WeightStore(const TensorFile& f, std::vector<std::string> ignore_prefixes = {"in/", "out/"});

    bool has(const std::string& name) const;
    Tensor get(const std::string& name, const Shape& expected);  // float32 copy, shape checked
    Tensor get(const std::string& name);                         // any shape
    std::vector<int64_t> get_i64(const std::string& name, const Shape& expected);
    // Marks a tensor as deliberately unused (e.g. BatchNorm's num_batches_tracked).
    void skip(const std::string& name);
    void check_all_used() const;

    // The model config: JSON in the metadata key "config".
    nlohmann::json config() const;
    const TensorFile& file() const { return f_; }

    // How the layers keep 3x3 conv weights (engine/pack_options.h); set before loading a model.
    // Loading for `exact` runs: WinoWeights::none (or per_call, which keeps the direct panels too).
    WinoWeights wino_weights = WinoWeights::per_call;
    // The GEMM layers' precision (engine/pack_options.h; layers/precision.h picks the packing).
    Precision precision = Precision::fp32;

  private:
    const TensorInfo& info(const std::string& name) const;
    bool ignored(const std::string& name) const;
    const TensorFile& f_;
    std::vector<std::string> ignore_;
    std::set<std::string> used_;
};

}  // namespace p3d
