#pragma once
// Arena: the per-inference memory pool for activations and kernel scratch.
//
// A caching allocator with size classes (<= 12.5 % rounding). A block returns to its class's free
// list when its last Tensor dies, and is handed out again to the next request of that class. Why
// this is allocation-free after the first frame: a frame makes the same sequence of requests every
// time, so the number of blocks a class ever needs at once is the same in every frame, and frame 1
// creates exactly that many. Peak memory follows tensor lifetimes (like a runtime's allocator), not
// the sum of all activations. Blocks are never returned to the OS while the Arena lives, so their
// pages are faulted in once (page faults are slow on the target machines).
//
// Not thread-safe: allocate from the model thread, never inside a parallel region.
#include <cstddef>
#include <cstdint>
#include <unordered_map>
#include <vector>

#include "engine/tensor.h"

namespace p3d {

class Arena {
  public:
    Arena() = default;
    Arena(const Arena&) = delete;
    Arena& operator=(const Arena&) = delete;
    ~Arena();

    Tensor alloc(const Shape& s);  // uninitialised, 64-byte aligned
    Tensor zeros(const Shape& s);

    size_t bytes_reserved() const { return reserved_; }  // all blocks ever created
    size_t bytes_in_use() const { return in_use_; }
    size_t peak_in_use() const { return peak_; }
    size_t blocks_created() const { return blocks_.size(); }

  private:
    struct Block;
    friend struct Block;
    void give_back(Block* b);
    static size_t size_class(size_t bytes);

    std::unordered_map<size_t, Block*> free_;  // class bytes -> singly linked free list
    std::vector<Block*> blocks_;
    size_t reserved_ = 0, in_use_ = 0, peak_ = 0;
};

}  // namespace p3d
