#include "engine/arena.h"

#include <cstring>

namespace p3d {

struct Arena::Block final : Holder {
    Arena* arena;
    size_t bytes;
    float* mem;
    Block* next = nullptr;
    Block(Arena* a, size_t b) : arena(a), bytes(b), mem(static_cast<float*>(aligned_alloc64(b))) {}
    void release() override { arena->give_back(this); }
};

size_t Arena::size_class(size_t bytes) {
    if (bytes <= 256) return 256;
    // Round up to a multiple of 2^(floor(log2(bytes)) - 3): at most 12.5 % waste.
    int lg = 63 - __builtin_clzll((unsigned long long)bytes);
    size_t step = size_t(1) << (lg - 3);
    return (bytes + step - 1) / step * step;
}

Tensor Arena::alloc(const Shape& s) {
    size_t cls = size_class((size_t)s.numel() * sizeof(float));
    Block*& head = free_[cls];
    Block* b = head;
    if (b) {
        head = b->next;
        b->next = nullptr;
    } else {
        b = new Block(this, cls);
        blocks_.push_back(b);
        reserved_ += cls;
    }
    in_use_ += cls;
    if (in_use_ > peak_) peak_ = in_use_;
    return Tensor(s, b->mem, b);
}

Tensor Arena::zeros(const Shape& s) {
    Tensor t = alloc(s);
    if (t.numel()) std::memset(t.data(), 0, (size_t)t.numel() * sizeof(float));
    return t;
}

void Arena::give_back(Block* b) {
    in_use_ -= b->bytes;
    Block*& head = free_[b->bytes];
    b->next = head;
    head = b;
}

Arena::~Arena() {
    // Tensors must not outlive their Arena; live blocks here are a caller bug, but freeing the
    // memory under them would be worse, so only free blocks that are idle.
    for (Block* b : blocks_) {
        if (b->refs == 0) {
            aligned_free64(b->mem);
            delete b;
        }
    }
}

}  // namespace p3d
