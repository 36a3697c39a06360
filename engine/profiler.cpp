#include "engine/profiler.h"

#include <cstdio>
#include <cstring>

namespace p3d {

void Profiler::add(const char* name, double ms) {
    for (Entry& e : entries_)
        if (e.name == name || std::strcmp(e.name, name) == 0) {
            e.total_ms += ms;
            ++e.calls;
            return;
        }
    entries_.push_back({name, ms, 1});
}

const char* Profiler::intern(const std::string& name) {
    for (const std::string& n : names_)
        if (n == name) return n.c_str();
    return names_.emplace_back(name).c_str();
}

std::string Profiler::table() const {
    std::string s;
    char buf[160];
    for (const Entry& e : entries_) {
        std::snprintf(buf, sizeof buf, "  %-28s %10.2f ms  (%lld calls)\n", e.name, e.total_ms,
                      (long long)e.calls);
        s += buf;
    }
    return s;
}

}  // namespace p3d
