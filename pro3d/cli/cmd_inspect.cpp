// pro3d inspect FILE : list tensors (name, dtype, shape) and the metadata of a weights/golden file.
#include <cstdio>
#include <string>

#include "pro3d/cli/cli.h"
#include "weights_io/tensor_file.h"

namespace p3d::cli {

void add_inspect_cmd(CLI::App& app) {
    auto* sub = app.add_subcommand("inspect", "list the tensors and metadata of a weights or golden file");
    static std::string file;
    sub->add_option("file", file, "a .safetensors file")->required();
    sub->callback([] {
        TensorFile f = TensorFile::open(file);
        int64_t total = 0;
        for (const TensorInfo& t : f.tensors()) {
            std::printf("%-64s %-5s %s\n", t.name.c_str(), dtype_name(t.dtype), t.to_shape().to_string().c_str());
            total += t.numel();
        }
        std::printf("%zu tensors, %lld elements\n", f.tensors().size(), (long long)total);
        for (const auto& [k, v] : f.metadata()) {
            std::string s = v.size() > 400 ? v.substr(0, 400) + "..." : v;
            std::printf("meta %s = %s\n", k.c_str(), s.c_str());
        }
    });
}

}  // namespace p3d::cli
