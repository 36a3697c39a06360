#pragma once
// Nesting limit for JSON read from files (docs/reliability.md "Limits"). nlohmann's parser is
// iterative, but its serializer (dump, used in error messages), comparison and copy recurse once
// per level, so a file of a few MiB of '[' overflows the stack (found by tests/fuzz). Every
// reader runs check_json_depth on the text before parsing it.
#include <string>

#include "engine/check.h"

namespace p3d {

constexpr int kMaxJsonDepth = 64;

// Throws InputError "<where>: JSON nested deeper than 64 levels"; brackets inside strings do not
// count. Says nothing about validity (the parser does that).
inline void check_json_depth(const char* b, const char* e, const std::string& where) {
    int depth = 0;
    bool str = false, esc = false;
    for (const char* p = b; p < e; ++p) {
        const char c = *p;
        if (str) {
            if (esc) esc = false;
            else if (c == '\\') esc = true;
            else if (c == '"') str = false;
        } else if (c == '"') {
            str = true;
        } else if (c == '[' || c == '{') {
            if (++depth > kMaxJsonDepth) throw_input(where, ": JSON nested deeper than ", kMaxJsonDepth, " levels");
        } else if (c == ']' || c == '}') {
            --depth;
        }
    }
}
inline void check_json_depth(const std::string& s, const std::string& where) {
    check_json_depth(s.data(), s.data() + s.size(), where);
}

}  // namespace p3d
