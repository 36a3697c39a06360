#pragma once
// Arena: the per-inference memory pool for activations and kernel scratch.
//
// One contiguous virtual address range (reserved with mmap, MAP_NORESERVE: physical pages appear
// only when first touched, and transparent huge pages are requested for it), carved by a best-fit
// allocator with coalescing free ranges. A range returns to the free list when its last Tensor
// dies. The range's used top only grows; pages below it stay mapped for the Arena's lifetime, so
// they are faulted in once (page faults are slow on the target machines) and never returned to
// the OS. A frame repeats the same requests in the same order, so from the second frame on the
// allocator finds the same free ranges again: no growth, no page faults, no heap allocation.
// Peak memory follows tensor lifetimes (≈ the sum of the live tensors at the worst point), not
// the number of distinct tensor sizes (a size-class cache keeps idle blocks of every size).
//
// Not thread-safe: allocate from the model thread, never inside a parallel region.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "engine/tensor.h"

namespace p3d {

class Arena {
  public:
    Arena();
    Arena(const Arena&) = delete;
    Arena& operator=(const Arena&) = delete;
    ~Arena();

    Tensor alloc(const Shape& s);  // uninitialised, 256-byte aligned
    Tensor zeros(const Shape& s);

    size_t bytes_reserved() const { return top_; }  // high-water mark of the pool (touched at most)
    size_t bytes_in_use() const { return in_use_; }
    size_t peak_in_use() const { return peak_; }
    size_t blocks_created() const { return grows_; }  // how many requests had to grow the pool

  private:
    struct Slot;
    friend struct Slot;
    struct Range {
        size_t off, size;
    };
    void reserve_region();
    void give_back(Slot* s);

    char* base_ = nullptr;
    size_t cap_ = 0, map_len_ = 0;
    char* map_ = nullptr;
    size_t top_ = 0, in_use_ = 0, peak_ = 0, grows_ = 0;
    std::vector<Range> free_;    // sorted by offset, never adjacent (coalesced)
    std::vector<Slot*> slots_;   // every holder ever made
    Slot* idle_slots_ = nullptr; // holders not attached to a live range
};

}  // namespace p3d
