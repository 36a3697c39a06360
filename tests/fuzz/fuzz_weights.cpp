// Weights / golden file (safetensors): header length, header JSON, dtypes, shapes, offsets,
// __metadata__; then every tensor is read (float or integer path) and the "config" metadata, when
// present, parsed as WeightStore does.
#include <cmath>

#include "engine/check.h"
#include "tests/fuzz/fuzz_util.h"
#include "weights_io/tensor_file.h"
#include "weights_io/weight_store.h"

using namespace p3d;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    try {
        TensorFile f = TensorFile::from_bytes("fuzz.safetensors", data, size);
        uint64_t total = 0;
        for (const TensorInfo& t : f.tensors()) {
            fuzz::check(t.end >= t.begin && t.end - t.begin == (uint64_t)t.numel() * dtype_size(t.dtype),
                        "accepted tensor has a consistent byte range");
            total += t.end - t.begin;
            if (t.dtype == DType::I32 || t.dtype == DType::I64) {
                std::vector<int64_t> v = f.read_i64(t);
                fuzz::check((int64_t)v.size() == t.numel(), "read_i64 size");
            } else {
                Tensor x = f.read_f32(t);
                fuzz::check(x.numel() == t.numel(), "read_f32 size");
            }
        }
        fuzz::check(total <= size, "tensors lie inside the file");
        if (f.metadata().count("config")) {
            WeightStore ws(f);
            (void)ws.config().dump();
        }
    } catch (const InputError&) {
    }
    return 0;
}
