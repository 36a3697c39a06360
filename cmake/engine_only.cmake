# P3D_ENGINE_ONLY: the engine without OpenCV, CLI11 or pro3d/ (docs/arm.md). Builds the static
# libraries p3d_engine, p3d_weights_io, p3d_layers (same sources and flags as the full build in
# CMakeLists.txt) and the Catch2 tests that need none of pro3d/ (P3D_ENGINE_TESTS below).
# Included from the top-level CMakeLists.txt, which stops after it. Used by the aarch64 cross
# build (cmake/toolchain-aarch64.cmake, scripts/test_arm.sh), where no arm64 OpenCV is installed.

# P3D_ARCH for this file: the aarch64 values, or the x86 ones of the full build.
if(P3D_ARCH STREQUAL "armv8.2")
  # Cortex-A76 / A78AE / A55 class: fp16 arithmetic and the dot product instructions. The library
  # refuses to start on a core without them (engine/cpu_features.cpp).
  set(P3D_ARCH_FLAGS -march=armv8.2-a+fp16+dotprod)
elseif(P3D_ARCH STREQUAL "armv8")
  set(P3D_ARCH_FLAGS -march=armv8-a)  # plain NEON: any aarch64 core (Cortex-A53, A72, ...)
elseif(P3D_ARCH STREQUAL "native")
  set(P3D_ARCH_FLAGS -march=native)
elseif(P3D_ARCH STREQUAL "avx2")
  set(P3D_ARCH_FLAGS -march=x86-64-v3 -mtune=generic)
elseif(P3D_ARCH STREQUAL "generic")
  set(P3D_ARCH_FLAGS -march=x86-64 -mtune=generic)
else()
  message(FATAL_ERROR "P3D_ARCH must be native, avx2, generic, armv8 or armv8.2 (got '${P3D_ARCH}')")
endif()
if(P3D_ARCH MATCHES "^armv8" AND NOT CMAKE_SYSTEM_PROCESSOR MATCHES "^(aarch64|arm64)$")
  message(FATAL_ERROR "P3D_ARCH=${P3D_ARCH} needs an aarch64 compiler: "
                      "-DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-aarch64.cmake (docs/arm.md)")
endif()
message(STATUS "pro3d: P3D_ENGINE_ONLY, P3D_ARCH=${P3D_ARCH} (${P3D_ARCH_FLAGS})")

find_package(OpenMP REQUIRED)
# nlohmann/json and Catch2 are header-only: a cross build takes the host's Debian headers through
# a folder of links (their CMake configs would put all of /usr/include, the x86-64 system headers,
# on the include path).
set(P3D_HOST_HEADERS ${CMAKE_BINARY_DIR}/host_headers)
file(MAKE_DIRECTORY ${P3D_HOST_HEADERS})
if(NOT EXISTS /usr/include/nlohmann/json.hpp OR NOT EXISTS /usr/include/catch2/catch.hpp)
  message(FATAL_ERROR "nlohmann-json3-dev and catch2 (Debian) are needed: scripts/setup.sh")
endif()
file(CREATE_LINK /usr/include/nlohmann ${P3D_HOST_HEADERS}/nlohmann SYMBOLIC)
file(CREATE_LINK /usr/include/catch2/catch.hpp ${P3D_HOST_HEADERS}/catch.hpp SYMBOLIC)
add_library(p3d_host_headers INTERFACE)
target_include_directories(p3d_host_headers SYSTEM INTERFACE ${P3D_HOST_HEADERS})

add_library(p3d_flags INTERFACE)
target_compile_options(p3d_flags INTERFACE ${P3D_ARCH_FLAGS} -fno-math-errno -Wall -Wextra
  -Wno-unused-parameter $<$<CONFIG:Release>:-O3>)
target_include_directories(p3d_flags INTERFACE ${CMAKE_SOURCE_DIR})
target_link_libraries(p3d_flags INTERFACE OpenMP::OpenMP_CXX)
if(P3D_SANITIZE)  # scripts/test_sanitize.sh (the TSan build is engine-only)
  target_compile_options(p3d_flags INTERFACE -fsanitize=${P3D_SANITIZE} -fno-sanitize-recover=all -O1 -g
    -fno-omit-frame-pointer)
  target_link_options(p3d_flags INTERFACE -fsanitize=${P3D_SANITIZE})
endif()

file(GLOB P3D_ENGINE_SRC CONFIGURE_DEPENDS engine/*.cpp engine/kernels/*.cpp)
set_source_files_properties(engine/cpu_features.cpp PROPERTIES COMPILE_DEFINITIONS "P3D_ARCH_NAME=\"${P3D_ARCH}\"")
add_library(p3d_engine STATIC ${P3D_ENGINE_SRC})
target_link_libraries(p3d_engine PUBLIC p3d_flags)
# engine/cpu_features.cpp is referenced by nothing: -u keeps its start-up check in every binary.
target_link_options(p3d_engine INTERFACE -Wl,-u,p3d_cpu_features_checked)

file(GLOB P3D_WIO_SRC CONFIGURE_DEPENDS weights_io/*.cpp)
add_library(p3d_weights_io STATIC ${P3D_WIO_SRC})
target_link_libraries(p3d_weights_io PUBLIC p3d_engine p3d_host_headers)

file(GLOB P3D_LAYERS_SRC CONFIGURE_DEPENDS layers/*.cpp)
add_library(p3d_layers STATIC ${P3D_LAYERS_SRC})
target_link_libraries(p3d_layers PUBLIC p3d_engine p3d_weights_io)

# The tests that include nothing from pro3d/, and the Catch2 tags each runs: [cli] needs the
# pro3d CLI. P3D_TEST_SHAPES=reduced (scripts/test_arm.sh) shrinks the few long shape sweeps.
set(P3D_ENGINE_TESTS test_engine_core test_engine_frames test_kernels_gemm test_kernels_conv
  test_kernels_conv_small test_attention_kernels test_layers_kernels test_layers_linear
  test_bev_deform_conv test_weights_io test_kernels_arm test_gemm_f16_arm)
if(P3D_BUILD_TESTS)
  enable_testing()
  add_library(p3d_catch_main OBJECT tests/catch_main.cpp)
  target_link_libraries(p3d_catch_main PUBLIC p3d_layers p3d_host_headers)
  foreach(name ${P3D_ENGINE_TESTS})
    add_executable(${name} tests/${name}.cpp $<TARGET_OBJECTS:p3d_catch_main>)
    target_link_libraries(${name} PRIVATE p3d_catch_main p3d_layers)
    add_test(NAME ${name} COMMAND ${name} --order rand --rng-seed 1234 ~[cli]
             WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
    # P3D_TEST_SHAPES is not set here: the tests inherit ctest's own (`P3D_TEST_SHAPES=reduced ctest`);
    # a configure-time copy would pin the value cmake saw (empty in scripts/test_arm.sh).
    set_tests_properties(${name} PROPERTIES ENVIRONMENT
      "P3D_SOURCE_DIR=${CMAKE_SOURCE_DIR};P3D_BINARY_DIR=${CMAKE_BINARY_DIR}")
  endforeach()
endif()

# pro3d/ (models, CLI) on aarch64: with the arm64 OpenCV sysroot of scripts/setup_arm_opencv.sh,
# e.g. -DP3D_ARM_SYSROOT=/opt/p3d-arm64-sysroot (cmake/arm_pro3d.cmake). Empty: engine-only.
set(P3D_ARM_SYSROOT "" CACHE PATH "arm64 OpenCV sysroot for building pro3d/ on aarch64 (empty: engine only)")
if(P3D_ARM_SYSROOT)
  if(NOT P3D_ARCH MATCHES "^armv8")
    message(FATAL_ERROR "P3D_ARM_SYSROOT is for the aarch64 builds (P3D_ARCH=armv8 / armv8.2)")
  endif()
  include(cmake/arm_pro3d.cmake)
endif()
