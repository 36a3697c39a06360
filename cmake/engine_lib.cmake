# The engine library, p3d_engine: engine/*.cpp (tensors, arena, threads, CPU checks) and the
# kernels, engine/kernels/*.cpp. Included by CMakeLists.txt after p3d_flags is defined.
#
# Floating-point contraction: the kernels are compiled with GCC's default -ffp-contract=fast
# (a*b+c may become one FMA where the ISA has it); everything else with -ffp-contract=off, so code
# outside the kernels computes the same bits for every -march, and the dispatch build (below)
# equals the fixed build of the ISA it runs, bit for bit.
#
# P3D_ARCH=dispatch (docs/perf.md "One x86-64 binary"): every target is compiled for plain x86-64
# except the kernels, which are compiled three times, for x86-64-v4 (avx512), x86-64-v3 (avx2) and
# x86-64 (scalar): the flags of the fixed builds P3D_ARCH=avx512 / avx2 / generic. Each set is
# linked into one object whose symbols get the suffix .isa_<ISA> (cmake/isa_objects.sh rename), and
# a generated trampoline per kernel entry point jumps through the table engine/cpu_features.cpp
# picks before main (the widest ISA the CPU runs, or $P3D_ISA).
file(GLOB P3D_ENGINE_CORE_SRC CONFIGURE_DEPENDS engine/*.cpp)
file(GLOB P3D_KERNEL_SRC CONFIGURE_DEPENDS engine/kernels/*.cpp)
set_source_files_properties(${P3D_KERNEL_SRC} PROPERTIES COMPILE_OPTIONS -ffp-contract=fast)
# The CPU check runs before anything else and must not itself use what it checks for.
set_source_files_properties(engine/cpu_features.cpp PROPERTIES COMPILE_OPTIONS "-march=x86-64;-mtune=generic"
  COMPILE_DEFINITIONS "P3D_ARCH_NAME=\"${P3D_ARCH}\"")

if(NOT P3D_ARCH STREQUAL "dispatch")
  add_library(p3d_engine STATIC ${P3D_ENGINE_CORE_SRC} ${P3D_KERNEL_SRC})
  # The features the fixed-ISA flags let the compiler use, for the start-up check.
  execute_process(COMMAND ${CMAKE_CXX_COMPILER} ${P3D_ARCH_FLAGS} -dM -E -x c++ /dev/null
    OUTPUT_VARIABLE P3D_ARCH_MACROS ERROR_QUIET)
  set(P3D_CPU_NEEDS "")
  foreach(f AVX2 FMA AVX512F AVX512BW AVX512DQ AVX512VL AVX512BF16 AVX512VNNI)
    if(P3D_ARCH_MACROS MATCHES "#define __${f}__ ")
      list(APPEND P3D_CPU_NEEDS P3D_BUILD_${f})
    endif()
  endforeach()
  set_property(SOURCE engine/cpu_features.cpp APPEND PROPERTY COMPILE_DEFINITIONS ${P3D_CPU_NEEDS})
else()
  set(P3D_ISAS avx512 avx2 scalar)  # widest first; the last is the baseline the table starts at
  set(P3D_ISA_FLAGS_avx512 -march=x86-64-v4 -mtune=generic)
  set(P3D_ISA_FLAGS_avx2 -march=x86-64-v3 -mtune=generic)
  set(P3D_ISA_FLAGS_scalar -march=x86-64 -mtune=generic)
  set(P3D_ISA_OBJS "")
  set(P3D_ISA_SYMS "")
  foreach(isa ${P3D_ISAS})
    add_library(p3d_kernels_${isa} OBJECT ${P3D_KERNEL_SRC})
    target_link_libraries(p3d_kernels_${isa} PRIVATE p3d_flags_common)
    target_compile_options(p3d_kernels_${isa} PRIVATE ${P3D_ISA_FLAGS_${isa}})
    set(obj ${CMAKE_BINARY_DIR}/isa/kernels_${isa}.o)
    set(syms ${CMAKE_BINARY_DIR}/isa/syms_${isa}.txt)
    add_custom_command(OUTPUT ${obj} ${syms}
      COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_BINARY_DIR}/isa
      COMMAND ${CMAKE_COMMAND} -E env LD=${CMAKE_LINKER}
        sh ${CMAKE_SOURCE_DIR}/cmake/isa_objects.sh rename ${isa} ${obj} ${syms} $<TARGET_OBJECTS:p3d_kernels_${isa}>
      DEPENDS p3d_kernels_${isa} $<TARGET_OBJECTS:p3d_kernels_${isa}> ${CMAKE_SOURCE_DIR}/cmake/isa_objects.sh
      COMMAND_EXPAND_LISTS VERBATIM
      COMMENT "kernels for ${isa}: one object, symbols renamed *.isa_${isa}")
    list(APPEND P3D_ISA_OBJS ${obj})
    list(APPEND P3D_ISA_SYMS ${syms})
  endforeach()
  set(P3D_ISA_GEN ${CMAKE_BINARY_DIR}/isa/isa_trampolines.cpp)
  add_custom_command(OUTPUT ${P3D_ISA_GEN}
    COMMAND sh ${CMAKE_SOURCE_DIR}/cmake/isa_objects.sh trampolines ${P3D_ISA_GEN} ${P3D_ISA_SYMS}
    DEPENDS ${P3D_ISA_SYMS} ${CMAKE_SOURCE_DIR}/cmake/isa_objects.sh VERBATIM
    COMMENT "kernel trampolines for ${P3D_ISAS}")
  set_source_files_properties(${P3D_ISA_OBJS} PROPERTIES EXTERNAL_OBJECT ON GENERATED ON)
  add_library(p3d_engine STATIC ${P3D_ENGINE_CORE_SRC} ${P3D_ISA_GEN} ${P3D_ISA_OBJS})
  set_property(SOURCE engine/cpu_features.cpp APPEND PROPERTY COMPILE_DEFINITIONS P3D_ISA_DISPATCH)
endif()
target_link_libraries(p3d_engine PUBLIC p3d_flags)
# engine/cpu_features.cpp is referenced by nothing: -u keeps its start-up check in every binary.
target_link_options(p3d_engine INTERFACE -Wl,-u,p3d_cpu_features_checked)
