#pragma once
// The weights / golden file: the safetensors layout.
//   [u64 little-endian header length N][N bytes of JSON header][data section]
//   header: {"name": {"dtype": "F32", "shape": [..], "data_offsets": [begin, end]}, ...,
//            "__metadata__": {"key": "string value", ...}}   (offsets relative to the data section)
// Validated on open (docs/weights-format.md lists every check); any failure throws InputError
// "<file>: tensor '<name>': <problem>". Floating tensors are converted to float32 on read.
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "engine/tensor.h"

namespace p3d {

class MappedFile;

enum class DType { F32, F16, BF16, I32, I64 };
const char* dtype_name(DType d);
size_t dtype_size(DType d);

struct TensorInfo {
    std::string name;
    DType dtype = DType::F32;
    std::vector<int64_t> shape;
    uint64_t begin = 0, end = 0;  // byte range inside the data section
    int64_t numel() const;
    Shape to_shape() const { return Shape::from(shape.begin(), shape.end()); }
};

class TensorFile {
  public:
    // Limits (docs/reliability.md "Limits"): the JSON header, and one tensor (elements; its bytes
    // must also lie inside the file, so reading it allocates at most 2x its stored bytes).
    static constexpr uint64_t kMaxHeaderBytes = 16ull << 20;  // 16 MiB
    static constexpr uint64_t kMaxTensorElements = 1ull << 31;

    static TensorFile open(const std::string& path);
    // The same checks over bytes in memory (a copy is kept); `where` names them in errors.
    static TensorFile from_bytes(const std::string& where, const uint8_t* data, size_t size);
    const std::string& path() const { return path_; }
    const std::vector<TensorInfo>& tensors() const { return infos_; }
    const TensorInfo* find(const std::string& name) const;
    const std::map<std::string, std::string>& metadata() const { return meta_; }
    // Metadata value, or throws InputError naming the file and the missing key.
    const std::string& meta(const std::string& key) const;

    Tensor read_f32(const TensorInfo& t) const;               // F32/F16/BF16 -> float32 copy
    std::vector<int64_t> read_i64(const TensorInfo& t) const;  // I32/I64 -> int64
    // Drops the mapped pages of a tensor from this process (they are re-read from the page cache
    // if touched again): a model that keeps packed copies then does not also hold the file in its
    // resident set while it loads.
    void release_pages(const TensorInfo& t) const;
    // Ends the load: throws InputError if the file was written in place since open() (the
    // tensors read may mix old and new bytes), then unmaps it. Metadata and the tensor list
    // stay; read_f32 / read_i64 afterwards are a contract error. A model that copied all its
    // weights calls it so that a later in-place overwrite or truncation of the file cannot
    // touch (or SIGBUS) the running process (docs/reliability.md "Weights updates").
    void unmap();
    bool mapped() const { return data_section_ != nullptr; }

  private:
    void parse(const uint8_t* p, uint64_t size);
    std::string path_;
    std::shared_ptr<MappedFile> map_;
    std::shared_ptr<std::vector<uint8_t>> mem_;  // from_bytes
    const uint8_t* data_section_ = nullptr;
    std::vector<TensorInfo> infos_;
    std::map<std::string, size_t> index_;
    std::map<std::string, std::string> meta_;
};

// Writer for tests and tools; tensors are laid out in insertion order, 64-byte aligned data start.
class TensorWriter {
  public:
    void add(const std::string& name, const Tensor& t);
    void add_f32(const std::string& name, const std::vector<int64_t>& shape, const float* data);
    void add_i64(const std::string& name, const std::vector<int64_t>& shape, const int64_t* data);
    void set_meta(const std::string& key, const std::string& value) { meta_[key] = value; }
    void save(const std::string& path) const;  // throws InputError if the path cannot be written

  private:
    struct Item {
        std::string name;
        DType dtype;
        std::vector<int64_t> shape;
        std::vector<uint8_t> bytes;
    };
    std::vector<Item> items_;
    std::map<std::string, std::string> meta_;
};

}  // namespace p3d
