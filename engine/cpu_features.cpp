// Start-up check of the CPU features the build was compiled for (P3D_ARCH: CMakeLists.txt,
// cmake/engine_only.cmake), and the kernel choice of the x86-64 dispatch build.
// * A fixed-ISA build (armv8.2: -march=armv8.2-a+fp16+dotprod; x86-64 native, avx512, avx2) lets
//   the compiler use those instructions anywhere; on a core without them the process would die of
//   SIGILL somewhere inside a kernel. Instead, before main, the library reads the CPU's features
//   (aarch64: the kernel's AT_HWCAP; x86-64: cpuid through __builtin_cpu_supports, which also
//   checks that the OS saves the vector state) and, when a needed feature is missing, prints one
//   line naming the build, the missing features and the build to use, and exits with status
//   kCpuFeaturesExit (docs/arm.md, docs/perf.md "One x86-64 binary"). This file is compiled for
//   the baseline ISA (cmake/engine_lib.cmake), so the check itself runs on any core.
// * P3D_ARCH=dispatch: the kernels exist once per ISA (cmake/isa_objects.sh); before main this
//   file points p3d_isa_table at the widest table the CPU runs, or at the one $P3D_ISA names.
// Linked into every binary by `-Wl,-u,p3d_cpu_features_checked`.
#include <cstdio>
#include <string>

#include <cstdlib>
#include <cstring>

#include "engine/cpu_features.h"

#if defined(__aarch64__) && defined(__linux__)
#include <asm/hwcap.h>
#include <sys/auxv.h>
#include <unistd.h>
#endif
#if defined(__x86_64__)
#include <unistd.h>
#endif

extern "C" {
// 1 once the check has passed (read by tests/test_kernels_arm.cpp); the anchor symbol for -u.
int p3d_cpu_features_checked = 0;
#if defined(P3D_ISA_DISPATCH)
// The generated trampolines (cmake/isa_objects.sh) jump through p3d_isa_table.
extern const void* p3d_isa_table;
extern const void* const p3d_isa_table_avx512[];
extern const void* const p3d_isa_table_avx2[];
extern const void* const p3d_isa_table_scalar[];
#endif
}

namespace {
const char* p3d_isa_path = nullptr;
}

namespace {

constexpr int kCpuFeaturesExit = 4;

#if defined(__aarch64__) && defined(__linux__)
__attribute__((constructor(101))) void check_cpu_features() {
    struct Need {
        unsigned long bit;
        const char* name;
    };
    static const Need needs[] = {
#if defined(__ARM_FEATURE_FP16_SCALAR_ARITHMETIC) || defined(__ARM_FEATURE_FP16_VECTOR_ARITHMETIC)
        {HWCAP_FPHP, "fphp"},
        {HWCAP_ASIMDHP, "asimdhp"},
#endif
#if defined(__ARM_FEATURE_DOTPROD)
        {HWCAP_ASIMDDP, "asimddp"},
#endif
        {HWCAP_ASIMD, "asimd"},
    };
    const unsigned long have = getauxval(AT_HWCAP);
    std::string missing;
    for (const Need& n : needs)
        if (!(have & n.bit)) missing += (missing.empty() ? "" : " ") + std::string(n.name);
    if (!missing.empty()) {
        std::fprintf(stderr,
                     "pro3d: this build needs CPU features this core lacks (%s); it was built for "
                     "P3D_ARCH=armv8.2 (fp16 + dotprod: Cortex-A55/A76/A78 and later); use a P3D_ARCH=armv8 "
                     "build on this core\n",
                     missing.c_str());
        std::fflush(stderr);
        _exit(kCpuFeaturesExit);
    }
    p3d_cpu_features_checked = 1;
}
#endif

#if defined(__x86_64__)
[[noreturn]] void refuse(const char* what, int status) {
    std::fprintf(stderr, "pro3d: %s\n", what);
    std::fflush(stderr);
    _exit(status);
}

#if defined(P3D_ISA_DISPATCH)
// Per ISA: the address table of cmake/isa_objects.sh and whether this CPU runs it.
struct IsaTable {
    const char* name;
    const void* const* table;
    bool runs;
};

__attribute__((constructor(101))) void pick_kernels() {
    __builtin_cpu_init();
    const IsaTable isas[] = {
        {"avx512", p3d_isa_table_avx512, __builtin_cpu_supports("x86-64-v4") > 0},
        {"avx2", p3d_isa_table_avx2, __builtin_cpu_supports("x86-64-v3") > 0},
        {"scalar", p3d_isa_table_scalar, true},
    };
    const char* want = std::getenv("P3D_ISA");
    const IsaTable* pick = nullptr;
    if (!want || !*want || std::strcmp(want, "best") == 0) {
        for (const IsaTable& t : isas)
            if (t.runs && !pick) pick = &t;
    } else {
        for (const IsaTable& t : isas)
            if (std::strcmp(want, t.name) == 0) pick = &t;
        static char msg[256];
        if (!pick) {
            std::snprintf(msg, sizeof msg, "error: P3D_ISA=%.32s is not a kernel path of this build (best, avx512, avx2, scalar)", want);
            refuse(msg, 2);
        }
        if (!pick->runs) {
            std::snprintf(msg, sizeof msg, "P3D_ISA=%s: this CPU cannot run the %s kernels (needs x86-64-%s)", pick->name,
                          pick->name, std::strcmp(pick->name, "avx512") == 0 ? "v4: AVX-512 F/BW/CD/DQ/VL" : "v3: AVX2, FMA, F16C, BMI2");
            refuse(msg, kCpuFeaturesExit);
        }
    }
    p3d_isa_table = pick->table;
    p3d_isa_path = pick->name;
    p3d_cpu_features_checked = 1;
}
#else
// A fixed-ISA x86-64 build: every feature the compiler was allowed to use must be present.
__attribute__((constructor(101))) void check_cpu_features() {
    __builtin_cpu_init();
    std::string missing;
    [[maybe_unused]] auto need = [&](bool have, const char* name) {
        if (!have) missing += (missing.empty() ? "" : " ") + std::string(name);
    };
#if defined(P3D_BUILD_AVX2)
    need(__builtin_cpu_supports("avx2"), "avx2");
#endif
#if defined(P3D_BUILD_FMA)
    need(__builtin_cpu_supports("fma"), "fma");
#endif
#if defined(P3D_BUILD_AVX512F)
    need(__builtin_cpu_supports("avx512f"), "avx512f");
#endif
#if defined(P3D_BUILD_AVX512BW)
    need(__builtin_cpu_supports("avx512bw"), "avx512bw");
#endif
#if defined(P3D_BUILD_AVX512DQ)
    need(__builtin_cpu_supports("avx512dq"), "avx512dq");
#endif
#if defined(P3D_BUILD_AVX512VL)
    need(__builtin_cpu_supports("avx512vl"), "avx512vl");
#endif
#if defined(P3D_BUILD_AVX512BF16)
    need(__builtin_cpu_supports("avx512bf16"), "avx512bf16");
#endif
#if defined(P3D_BUILD_AVX512VNNI)
    need(__builtin_cpu_supports("avx512vnni"), "avx512vnni");
#endif
    if (!missing.empty()) {
        static char msg[512];
        std::snprintf(msg, sizeof msg,
                      "this build needs CPU features this core lacks (%s); it was built for P3D_ARCH=%s; "
                      "use a P3D_ARCH=dispatch build (kernels for every x86-64 CPU) on this core",
                      missing.c_str(), P3D_ARCH_NAME);
        refuse(msg, kCpuFeaturesExit);
    }
    p3d_cpu_features_checked = 1;
}
#endif
#endif  // __x86_64__

}  // namespace

namespace p3d {
const char* build_arch() { return P3D_ARCH_NAME; }
const char* dispatch_path() { return p3d_isa_path; }
}  // namespace p3d
