#pragma once
// Counts heap allocations made by the whole process (every thread, every library) while
// `alloc_counting` is on, by interposing glibc's allocation entry points. Include from exactly one
// test file per executable.
#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <malloc.h>

extern "C" {
void* __libc_malloc(size_t);
void* __libc_calloc(size_t, size_t);
void* __libc_realloc(void*, size_t);
void* __libc_memalign(size_t, size_t);
}

inline std::atomic<bool> alloc_counting{false};
inline std::atomic<long> alloc_count{0};

static inline void note_alloc() {
    if (alloc_counting.load(std::memory_order_relaxed)) alloc_count.fetch_add(1, std::memory_order_relaxed);
}

extern "C" {
void* malloc(size_t n) noexcept {
    note_alloc();
    return __libc_malloc(n);
}
void* calloc(size_t a, size_t b) noexcept {
    note_alloc();
    return __libc_calloc(a, b);
}
void* realloc(void* p, size_t n) noexcept {
    note_alloc();
    return __libc_realloc(p, n);
}
void* aligned_alloc(size_t al, size_t n) noexcept {
    note_alloc();
    return __libc_memalign(al, n);
}
void* memalign(size_t al, size_t n) noexcept {
    note_alloc();
    return __libc_memalign(al, n);
}
int posix_memalign(void** out, size_t al, size_t n) noexcept {
    note_alloc();
    void* p = __libc_memalign(al, n);
    if (!p) return 12;  // ENOMEM
    *out = p;
    return 0;
}
}

// Allocations made by fn().
template <class F>
long count_allocations(F&& fn) {
    alloc_count = 0;
    alloc_counting = true;
    fn();
    alloc_counting = false;
    return alloc_count.load();
}
