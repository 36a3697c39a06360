#include "engine/arena.h"

#include <sys/mman.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>

#include "engine/check.h"

namespace p3d {

namespace {
constexpr size_t kAlign = 256;                    // granularity and alignment of every range
constexpr size_t kHuge = size_t(2) << 20;         // base alignment, so huge pages can back it
constexpr size_t kMaxReserve = size_t(64) << 30;  // virtual only (MAP_NORESERVE)
constexpr size_t kMinReserve = size_t(256) << 20;

// The first range tried: kMaxReserve, or P3D_ARENA_RESERVE_MB (>= 256) from the environment. Why
// the knob: qemu-user keeps a descriptor per reserved guest page, so a 64 GiB reservation costs
// it ~20 s per Arena (scripts/test_arm.sh sets 2048); also for hosts with a small address space.
size_t first_reserve() {
    static const size_t r = [] {
        const char* e = std::getenv("P3D_ARENA_RESERVE_MB");
        const long long mb = e ? std::atoll(e) : 0;
        return mb >= 256 ? std::min(size_t(mb) << 20, kMaxReserve) : kMaxReserve;
    }();
    return r;
}
}  // namespace

struct Arena::Slot final : Holder {
    Arena* arena = nullptr;
    size_t off = 0, size = 0;
    Slot* next = nullptr;
    void release() override { arena->give_back(this); }
};

Arena::Arena() { free_.reserve(1024); }

void Arena::reserve_region() {
    // Try a large virtual range first; halve if the system refuses (strict overcommit).
    for (size_t cap = first_reserve(); cap >= kMinReserve; cap /= 2) {
        void* m = mmap(nullptr, cap + kHuge, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
        if (m == MAP_FAILED) continue;
        map_ = static_cast<char*>(m);
        map_len_ = cap + kHuge;
        base_ = reinterpret_cast<char*>((reinterpret_cast<uintptr_t>(map_) + kHuge - 1) / kHuge * kHuge);
        cap_ = cap;
#ifdef MADV_HUGEPAGE
        madvise(base_, cap_, MADV_HUGEPAGE);  // fewer faults and TLB misses; ignored if unsupported
#endif
        return;
    }
    P3D_CHECK(false, "arena: cannot reserve ", kMinReserve >> 20, " MB of address space");
}

Tensor Arena::alloc(const Shape& s) {
    if (!base_) reserve_region();
    const size_t need = std::max<size_t>(kAlign, ((size_t)s.numel() * sizeof(float) + kAlign - 1) / kAlign * kAlign);
    // Best fit (smallest free range that holds it; lowest offset on ties).
    size_t best = free_.size();
    for (size_t i = 0; i < free_.size(); ++i)
        if (free_[i].size >= need && (best == free_.size() || free_[i].size < free_[best].size)) best = i;
    size_t off;
    if (best < free_.size()) {
        off = free_[best].off;
        if (free_[best].size == need)
            free_.erase(free_.begin() + (ptrdiff_t)best);
        else
            free_[best].off += need, free_[best].size -= need;
    } else {
        // Grow the top; a free range ending at the top is absorbed.
        off = top_;
        if (!free_.empty() && free_.back().off + free_.back().size == top_) {
            off = free_.back().off;
            free_.pop_back();
        }
        P3D_CHECK(off + need <= cap_, "arena: out of reserved address space (", cap_ >> 20, " MB)");
        top_ = off + need;
        ++grows_;
    }
    Slot* h = idle_slots_;
    if (h) {
        idle_slots_ = h->next;
    } else {
        h = new Slot;
        h->arena = this;
        slots_.push_back(h);
    }
    h->off = off, h->size = need, h->next = nullptr;
    in_use_ += need;
    peak_ = std::max(peak_, in_use_);
    return Tensor(s, reinterpret_cast<float*>(base_ + off), h);
}

Tensor Arena::zeros(const Shape& s) {
    Tensor t = alloc(s);
    if (t.numel()) std::memset(t.data(), 0, (size_t)t.numel() * sizeof(float));
    return t;
}

void Arena::give_back(Slot* h) {
    in_use_ -= h->size;
    size_t off = h->off, size = h->size;
    auto it = std::lower_bound(free_.begin(), free_.end(), off, [](const Range& r, size_t o) { return r.off < o; });
    if (it != free_.begin() && std::prev(it)->off + std::prev(it)->size == off) {  // merge with the previous
        --it;
        it->size += size;
        if (std::next(it) != free_.end() && it->off + it->size == std::next(it)->off) {
            it->size += std::next(it)->size;
            free_.erase(std::next(it));
        }
    } else if (it != free_.end() && off + size == it->off) {  // merge with the next
        it->off = off;
        it->size += size;
    } else {
        free_.insert(it, Range{off, size});
    }
    h->next = idle_slots_;
    idle_slots_ = h;
}

Arena::~Arena() {
    // Tensors must not outlive their Arena; if some still do (a caller bug), keep the memory
    // under them mapped rather than pull it away.
    bool live = false;
    for (Slot* h : slots_) live = live || h->refs > 0;
    if (!live) {
        for (Slot* h : slots_) delete h;
        if (map_) munmap(map_, map_len_);
    }
}

}  // namespace p3d
