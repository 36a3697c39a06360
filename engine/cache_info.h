#pragma once
// The data caches of the CPU the engine runs on, read once at first use (not constants of one
// CPU): Linux sysfs (cpu0's cache/index*: per instance), else sysconf (glibc reads CPUID on
// x86-64; virtual machines often hide sysfs caches), else the fallback. Only traversal-order and prefetch heuristics use them; results never depend on them.
#include <cstdint>

namespace p3d {

struct CacheInfo {
    int64_t l1d = 0, l2 = 0, l3 = 0;  // bytes per core (L3: per package); 0 = unknown
    const char* source = "";           // "sysconf", "sysfs" or "fallback"
};

// The first call reads; later calls return the same values. l2 is never 0 (fallback 1 MiB).
const CacheInfo& cache_info();

// Parses a sysfs cache size ("48K", "1024K", "32M", "512"): bytes, 0 if malformed.
int64_t parse_cache_size(const char* s);

}  // namespace p3d
