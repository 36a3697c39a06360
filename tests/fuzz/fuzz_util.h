#pragma once
// Shared by the libFuzzer harnesses (tests/fuzz/README.md). A harness feeds one input to a parser;
// InputError is the expected outcome of bad input, anything else escaping (another exception
// type, a crash, a sanitizer report, a leak, a hang) is a finding. `check` states a property of
// accepted input; when it fails the harness aborts, so libFuzzer saves the input.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <utility>

namespace p3d::fuzz {

inline void check(bool ok, const char* what) {
    if (!ok) {
        std::fprintf(stderr, "fuzz property failed: %s\n", what);
        std::abort();
    }
}

// Splits the input at the first NUL byte: (before, after). No NUL: (all, "").
inline std::pair<std::string, std::string> split2(const uint8_t* d, size_t n) {
    std::string s(reinterpret_cast<const char*>(d), n);
    const size_t z = s.find('\0');
    if (z == std::string::npos) return {s, ""};
    return {s.substr(0, z), s.substr(z + 1)};
}

}  // namespace p3d::fuzz
