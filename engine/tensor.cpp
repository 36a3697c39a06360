#include "engine/tensor.h"

#include <cstdlib>
#include <cstring>
#include <new>

namespace p3d {

void* aligned_alloc64(size_t bytes) {
    size_t n = (bytes + 63) / 64 * 64;
    if (n == 0) n = 64;
    void* p = std::aligned_alloc(64, n);
    if (!p) throw std::bad_alloc();
    return p;
}
void aligned_free64(void* p) { std::free(p); }

namespace {
struct HeapHolder final : Holder {
    void* mem;
    explicit HeapHolder(void* m) : mem(m) {}
    void release() override {
        aligned_free64(mem);
        delete this;
    }
};
}  // namespace

Tensor Tensor::empty(const Shape& s) {
    void* m = aligned_alloc64((size_t)s.numel() * sizeof(float));
    return Tensor(s, static_cast<float*>(m), new HeapHolder(m));
}

Tensor Tensor::zeros(const Shape& s) {
    Tensor t = empty(s);
    t.fill(0.f);
    return t;
}

Tensor Tensor::reshape(const Shape& s) const {
    P3D_CHECK(s.numel() == numel(), "reshape ", shape_.to_string(), " -> ", s.to_string());
    return Tensor(s, data_, h_);
}

Tensor Tensor::slice0(int64_t b, int64_t e) const {
    P3D_CHECK(ndim() >= 1 && 0 <= b && b <= e && e <= shape_.d[0], "slice0 [", b, ",", e, ") of ",
              shape_.to_string());
    Shape s = shape_;
    s.d[0] = e - b;
    int64_t inner = shape_.d[0] ? numel() / shape_.d[0] : 0;
    return Tensor(s, data_ + b * inner, h_);
}

Tensor Tensor::index0(int64_t i) const {
    Tensor t = slice0(i, i + 1);
    Shape s;
    for (int k = 1; k < shape_.nd; ++k) s.d[s.nd++] = shape_.d[k];
    return t.reshape(s);
}

Tensor Tensor::clone() const {
    Tensor t = empty(shape_);
    if (numel()) std::memcpy(t.data(), data_, (size_t)numel() * sizeof(float));
    return t;
}

void Tensor::copy_from(const Tensor& src) {
    P3D_CHECK(src.numel() == numel(), "copy_from ", src.shape().to_string(), " -> ",
              shape_.to_string());
    if (numel()) std::memmove(data_, src.data(), (size_t)numel() * sizeof(float));
}

void Tensor::fill(float v) {
    int64_t n = numel();
    for (int64_t i = 0; i < n; ++i) data_[i] = v;
}

}  // namespace p3d
