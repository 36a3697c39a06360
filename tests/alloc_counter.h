#pragma once
// Counts heap allocations made by the whole process (every thread, every library) while
// `alloc_counting` is on, by interposing glibc's allocation entry points. Include from exactly one
// test file per executable. Under ASan / TSan (scripts/test_sanitize.sh), whose runtime owns
// malloc, the count comes from the sanitizer's allocation hook instead (every malloc, calloc,
// realloc that allocates, aligned allocation and operator new).
#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <malloc.h>

#if defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer)
#define P3D_ALLOC_HOOKS 1
#endif
#endif
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define P3D_ALLOC_HOOKS 1
#endif

inline std::atomic<bool> alloc_counting{false};
inline std::atomic<long> alloc_count{0};

static inline void note_alloc() {
    if (alloc_counting.load(std::memory_order_relaxed)) alloc_count.fetch_add(1, std::memory_order_relaxed);
}

#ifdef P3D_ALLOC_HOOKS
extern "C" int __sanitizer_install_malloc_and_free_hooks(void (*malloc_hook)(const volatile void*, size_t),
                                                         void (*free_hook)(const volatile void*));
static void p3d_malloc_hook(const volatile void*, size_t) { note_alloc(); }
static void p3d_free_hook(const volatile void*) {}
[[maybe_unused]] static const int p3d_alloc_hooks = __sanitizer_install_malloc_and_free_hooks(p3d_malloc_hook, p3d_free_hook);
#else
extern "C" {
void* __libc_malloc(size_t);
void* __libc_calloc(size_t, size_t);
void* __libc_realloc(void*, size_t);
void* __libc_memalign(size_t, size_t);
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
#endif  // P3D_ALLOC_HOOKS

// Allocations made by fn().
template <class F>
long count_allocations(F&& fn) {
    alloc_count = 0;
    alloc_counting = true;
    fn();
    alloc_counting = false;
    return alloc_count.load();
}
