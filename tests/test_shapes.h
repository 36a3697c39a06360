#pragma once
// P3D_TEST_SHAPES=reduced: the shape set of the emulated runs (scripts/test_arm.sh runs the suite
// under qemu-aarch64, many times slower than native). The long sweeps keep a fixed subset that still
// covers every axis (e.g. each shape with one epilogue instead of four, every 8th case of the
// small-cout sweep, fewer rows in the row-blocked layers); every x86 build runs the full set.
#include <cstdlib>
#include <cstring>

namespace p3d::testutil {

inline bool reduced_shapes() {
    static const bool r = [] {
        const char* e = std::getenv("P3D_TEST_SHAPES");
        return e && std::strcmp(e, "reduced") == 0;
    }();
    return r;
}

}  // namespace p3d::testutil
