#pragma once
// What the build targets and what runs (engine/cpu_features.cpp).
namespace p3d {
// The build's P3D_ARCH: "native", "avx512", "avx2", "generic", "dispatch", "armv8", "armv8.2".
const char* build_arch();
// P3D_ARCH=dispatch: the kernel table picked at start-up ("avx512", "avx2" or "scalar": the widest
// this CPU runs, or the one $P3D_ISA names). Other builds: nullptr (one kernel build, compiled in).
const char* dispatch_path();
}  // namespace p3d
