// Start-up check of the CPU features the build was compiled for (P3D_ARCH: CMakeLists.txt,
// cmake/engine_only.cmake). An armv8.2 build (-march=armv8.2-a+fp16+dotprod) lets the compiler use
// fp16 and dot-product instructions anywhere; on a core without them (Cortex-A53, A72) the process
// would die of SIGILL somewhere inside a kernel. Instead, before main, the library reads the
// kernel's AT_HWCAP and, when a needed feature is missing, prints one line naming the build, the
// missing features and the build to use, and exits with status kCpuFeaturesExit (docs/arm.md).
// Linked into every binary by `-Wl,-u,p3d_cpu_features_checked` (cmake/engine_only.cmake).
#include <cstdio>
#include <string>

#if defined(__aarch64__) && defined(__linux__)
#include <asm/hwcap.h>
#include <sys/auxv.h>
#include <unistd.h>
#endif

extern "C" {
// 1 once the check has passed (read by tests/test_kernels_arm.cpp); the anchor symbol for -u.
int p3d_cpu_features_checked = 0;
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

}  // namespace
