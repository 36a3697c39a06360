#pragma once
// Helpers of the golden test executables (tests/test_*_golden.cpp).
#include <cstdio>
#include <cstdlib>
#include <string>

#include "pro3d/tools/golden/golden.h"

namespace p3d::testing {

inline std::string source_dir() {
    const char* s = std::getenv("P3D_SOURCE_DIR");
    return s ? s : ".";
}

// One line per output (max-abs, max-rel, NMSE, verdict) and the mismatch detail of failures.
inline std::string golden_report(const GoldenReport& r) {
    std::string s = r.file + " [" + r.graph + "]" + (r.error.empty() ? "" : " ERROR: " + r.error) + "\n";
    for (const CompareResult& o : r.outputs) {
        char line[256];
        std::snprintf(line, sizeof line, "  %-24s max_abs %.3e max_rel %.3e nmse %.3e %s\n", o.name.c_str(), o.max_abs,
                      o.max_rel, o.nmse, o.pass ? "PASS" : "FAIL");
        s += line;
        if (!o.pass) s += o.detail;
    }
    return s;
}

}  // namespace p3d::testing
