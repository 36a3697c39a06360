#pragma once
// Tensor: float32, contiguous, row-major, up to 6 dims in PyTorch order, data 64-byte aligned
// when the tensor owns or pools its memory. A value type: copies share the storage.
//
// Storage lifetime is an intrusive, atomic reference count (Holder). Why not shared_ptr: a
// shared_ptr control block is a heap allocation, and the per-frame path must make none; a pooled
// Arena block carries its own count instead. The count is atomic because packed weights are
// shared by detector instances running on separate threads (pro3d::Model), and model code copies
// weight Tensors (views, reshapes) in its forward passes. Kernels running on OpenMP threads see
// raw pointers, never Tensor objects.
#include <atomic>
#include <cstddef>
#include <cstdint>

#include "engine/shape.h"

namespace p3d {

struct Holder {
    std::atomic<int> refs{0};
    virtual void release() = 0;  // called when refs drops to 0
  protected:
    ~Holder() = default;
};

class Tensor {
  public:
    Tensor() = default;
    Tensor(const Shape& s, float* data, Holder* h) : data_(data), shape_(s), h_(h) { retain(); }
    Tensor(const Tensor& o) : data_(o.data_), shape_(o.shape_), h_(o.h_) { retain(); }
    Tensor(Tensor&& o) noexcept : data_(o.data_), shape_(o.shape_), h_(o.h_) {
        o.data_ = nullptr;
        o.h_ = nullptr;
        o.shape_ = Shape();
    }
    Tensor& operator=(const Tensor& o) {
        if (this != &o) {
            Tensor t(o);
            swap(t);
        }
        return *this;
    }
    Tensor& operator=(Tensor&& o) noexcept {
        if (this != &o) {
            Tensor t(std::move(o));
            swap(t);
        }
        return *this;
    }
    ~Tensor() { drop(); }

    // Heap-owned, 64-byte aligned, uninitialised (for load-time use: packed weights, outputs).
    static Tensor empty(const Shape& s);
    static Tensor zeros(const Shape& s);
    // Non-owning view of memory owned elsewhere (mmap'd weights, caller buffers).
    static Tensor view(float* p, const Shape& s) { return Tensor(s, p, nullptr); }
    static Tensor view(const float* p, const Shape& s) { return Tensor(s, const_cast<float*>(p), nullptr); }

    bool defined() const { return data_ != nullptr || shape_.nd > 0; }
    // Tensors sharing this storage (0 for unowned views): 1 means this one alone may overwrite it.
    int use_count() const { return h_ ? h_->refs.load(std::memory_order_relaxed) : 0; }
    float* data() { return data_; }
    const float* data() const { return data_; }
    const Shape& shape() const { return shape_; }
    int ndim() const { return shape_.nd; }
    int64_t dim(int i) const { return shape_[i]; }
    int64_t numel() const { return shape_.numel(); }

    // Views sharing the storage (metadata only).
    Tensor reshape(const Shape& s) const;
    Tensor slice0(int64_t begin, int64_t end) const;  // rows [begin, end) of the outermost dim
    Tensor index0(int64_t i) const;                   // drops the outermost dim
    // Deep copy into heap memory.
    Tensor clone() const;
    void copy_from(const Tensor& src);  // same numel required
    void fill(float v);

  private:
    void retain() {
        if (h_) h_->refs.fetch_add(1, std::memory_order_relaxed);
    }
    void drop() {
        if (h_ && h_->refs.fetch_sub(1, std::memory_order_acq_rel) == 1) h_->release();
        h_ = nullptr;
    }
    void swap(Tensor& o) noexcept {
        std::swap(data_, o.data_);
        std::swap(shape_, o.shape_);
        std::swap(h_, o.h_);
    }
    float* data_ = nullptr;
    Shape shape_;
    Holder* h_ = nullptr;
};

// 64-byte aligned heap memory helpers (used by Tensor::empty and packed weights).
void* aligned_alloc64(size_t bytes);
void aligned_free64(void* p);

}  // namespace p3d
