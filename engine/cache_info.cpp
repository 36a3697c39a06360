#include "engine/cache_info.h"

#include <unistd.h>

#include <cctype>
#include <cstdio>
#include <cstring>
#include <string>

namespace p3d {

int64_t parse_cache_size(const char* s) {
    if (!s || !std::isdigit((unsigned char)*s)) return 0;
    int64_t v = 0;
    while (std::isdigit((unsigned char)*s)) {
        v = v * 10 + (*s++ - '0');
        if (v > (int64_t(1) << 40)) return 0;
    }
    int64_t mul = 1;
    if (*s == 'K' || *s == 'k') mul = 1024, ++s;
    else if (*s == 'M' || *s == 'm') mul = 1024 * 1024, ++s;
    while (*s == '\n' || *s == ' ') ++s;
    return *s ? 0 : v * mul;
}

static std::string read_line(const std::string& path) {
    std::FILE* f = std::fopen(path.c_str(), "r");
    if (!f) return {};
    char b[64] = {};
    const bool ok = std::fgets(b, sizeof b, f) != nullptr;
    std::fclose(f);
    if (!ok) return {};
    std::string s(b);
    while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
    return s;
}

// cpu0's cache/indexN: level + type (Data / Unified) + size.
static void from_sysfs(CacheInfo& c) {
    for (int i = 0; i < 8; ++i) {
        const std::string d = "/sys/devices/system/cpu/cpu0/cache/index" + std::to_string(i) + "/";
        const std::string lv = read_line(d + "level"), ty = read_line(d + "type");
        if (lv.empty()) continue;
        if (ty != "Data" && ty != "Unified") continue;
        const int64_t sz = parse_cache_size(read_line(d + "size").c_str());
        if (lv == "1" && !c.l1d) c.l1d = sz;
        if (lv == "2" && !c.l2) c.l2 = sz;
        if (lv == "3" && !c.l3) c.l3 = sz;
    }
}

static CacheInfo read_caches() {
    CacheInfo c;
    from_sysfs(c);
    if (c.l2 > 0) {
        c.source = "sysfs";
        return c;
    }
    c = CacheInfo();
#ifdef _SC_LEVEL2_CACHE_SIZE
    const long l1 = sysconf(_SC_LEVEL1_DCACHE_SIZE), l2 = sysconf(_SC_LEVEL2_CACHE_SIZE),
               l3 = sysconf(_SC_LEVEL3_CACHE_SIZE);
    if (l2 > 0) {
        c.l1d = l1 > 0 ? l1 : 0, c.l2 = l2, c.l3 = l3 > 0 ? l3 : 0, c.source = "sysconf";
        return c;
    }
#endif
    c.l2 = 1 << 20, c.source = "fallback";
    return c;
}

const CacheInfo& cache_info() {
    static const CacheInfo c = read_caches();
    return c;
}

}  // namespace p3d
