#include "engine/tensor.h"

#include <sys/mman.h>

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
// Large tensors (weights at load) get their own mapping: freed ones go straight back to the OS
// instead of leaving holes in the malloc heap between long-lived packed weights (at load, every
// temporary float copy would otherwise stay resident), and huge pages can back them.
struct MapHolder final : Holder {
    void* mem;
    size_t len;
    MapHolder(void* m, size_t n) : mem(m), len(n) {}
    void release() override {
        munmap(mem, len);
        delete this;
    }
};
constexpr size_t kMapMin = size_t(1) << 20;
}  // namespace

Tensor Tensor::empty(const Shape& s) {
    const size_t bytes = (size_t)s.numel() * sizeof(float);
    if (bytes >= kMapMin) {
        const size_t len = (bytes + 4095) / 4096 * 4096;
        void* m = mmap(nullptr, len, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
        if (m == MAP_FAILED) throw std::bad_alloc();
#ifdef MADV_HUGEPAGE
        if (len >= (size_t(2) << 20)) madvise(m, len, MADV_HUGEPAGE);
#endif
        return Tensor(s, static_cast<float*>(m), new MapHolder(m, len));
    }
    void* m = aligned_alloc64(bytes);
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
