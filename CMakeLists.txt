cmake_minimum_required(VERSION 3.25)
project(pro3d_engine VERSION 0.5.0 LANGUAGES CXX)  # the one place the version is set

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
find_program(P3D_CCACHE ccache)
if(P3D_CCACHE)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${P3D_CCACHE})
endif()
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

# P3D_ARCH: native (default: tuned for the build machine), avx512 (x86-64-v4: any CPU with
# AVX-512 F/BW/CD/DQ/VL), avx2 (x86-64-v3: AVX2+FMA), generic (plain x86-64: the scalar kernel
# path only), dispatch (one binary for every x86-64 CPU: the kernels of avx512, avx2 and generic
# compiled in, the widest the CPU runs picked at start-up; cmake/engine_lib.cmake).
set(P3D_ARCH "native" CACHE STRING "Target ISA: native | avx512 | avx2 | generic | dispatch")
set_property(CACHE P3D_ARCH PROPERTY STRINGS native avx512 avx2 generic dispatch)
option(P3D_BUILD_TESTS "Build the Catch2 tests" ON)
option(P3D_BUILD_BENCH "Build the benchmarks" ON)
# P3D_FUZZ=ON: only the libFuzzer harnesses of tests/fuzz (clang++; own build dir, scripts/fuzz.sh).
option(P3D_FUZZ "Build only the libFuzzer harnesses (tests/fuzz, clang++)" OFF)
# P3D_SANITIZE: e.g. address,undefined or thread: every target built with -fsanitize=..., -O1 -g
# (scripts/test_sanitize.sh; docs/reliability.md "Sanitizers").
set(P3D_SANITIZE "" CACHE STRING "Sanitizers for every target (address,undefined | thread), empty = none")

# ---- ARM / engine-only builds (docs/arm.md; cmake/engine_only.cmake) ----
# P3D_ARCH=armv8.2 | armv8 (aarch64, with cmake/toolchain-aarch64.cmake) imply P3D_ENGINE_ONLY:
# engine/, weights_io/, layers/ and their tests, without OpenCV, CLI11 or pro3d/.
set_property(CACHE P3D_ARCH APPEND PROPERTY STRINGS armv8 armv8.2)
if(P3D_ARCH MATCHES "^armv8")
  set(P3D_ENGINE_ONLY ON CACHE BOOL "" FORCE)
endif()
option(P3D_ENGINE_ONLY "Build only engine/, weights_io/, layers/ and their tests (no OpenCV)" OFF)
if(P3D_ENGINE_ONLY)
  include(cmake/engine_only.cmake)
  return()
endif()
# ---- end ARM / engine-only ----

if(P3D_ARCH STREQUAL "native")
  set(P3D_ARCH_FLAGS -march=native)
elseif(P3D_ARCH STREQUAL "avx512")
  set(P3D_ARCH_FLAGS -march=x86-64-v4 -mtune=generic)
elseif(P3D_ARCH STREQUAL "avx2")
  set(P3D_ARCH_FLAGS -march=x86-64-v3 -mtune=generic)
elseif(P3D_ARCH STREQUAL "generic" OR P3D_ARCH STREQUAL "dispatch")
  set(P3D_ARCH_FLAGS -march=x86-64 -mtune=generic)  # dispatch: all but the kernels
else()
  message(FATAL_ERROR "P3D_ARCH must be native, avx512, avx2, generic or dispatch (got '${P3D_ARCH}')")
endif()
message(STATUS "pro3d: P3D_ARCH=${P3D_ARCH} (${P3D_ARCH_FLAGS})")

find_package(OpenMP REQUIRED)
find_package(nlohmann_json 3.11 REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs videoio)
find_package(CLI11 REQUIRED)

# Flags shared by every target of the project. No -ffast-math: goldens need IEEE semantics
# (inf in DINO's query selection, exact softmax). -fno-math-errno lets sqrt/exp vectorise.
# -ffp-contract=off everywhere but the kernels (cmake/engine_lib.cmake). p3d_flags_common has
# all but the ISA flags (the dispatch build's kernel objects add their own).
add_library(p3d_flags_common INTERFACE)
target_compile_options(p3d_flags_common INTERFACE -fno-math-errno -ffp-contract=off -Wall -Wextra
  -Wno-unused-parameter $<$<CONFIG:Release>:-O3>)
target_include_directories(p3d_flags_common INTERFACE $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}>
  $<BUILD_INTERFACE:${CMAKE_BINARY_DIR}/include>)
configure_file(pro3d/api/version.h.in ${CMAKE_BINARY_DIR}/include/pro3d/api/version.h @ONLY)
target_link_libraries(p3d_flags_common INTERFACE OpenMP::OpenMP_CXX)
if(P3D_SANITIZE)
  target_compile_options(p3d_flags_common INTERFACE -fsanitize=${P3D_SANITIZE} -fno-sanitize-recover=all -O1 -g
    -fno-omit-frame-pointer)
  target_link_options(p3d_flags_common INTERFACE -fsanitize=${P3D_SANITIZE})
endif()
add_library(p3d_flags INTERFACE)
target_compile_options(p3d_flags INTERFACE ${P3D_ARCH_FLAGS})
target_link_libraries(p3d_flags INTERFACE p3d_flags_common)
if(P3D_FUZZ)
  add_subdirectory(tests/fuzz)
  return()
endif()

# Libraries, one per folder; dependencies run one way (tests/check_layering.sh enforces the
# includes): engine <- weights_io ; engine <- layers <- models <- api ; models <- tools <- cli.
include(cmake/engine_lib.cmake)

file(GLOB P3D_WIO_SRC CONFIGURE_DEPENDS weights_io/*.cpp)
add_library(p3d_weights_io STATIC ${P3D_WIO_SRC})
target_link_libraries(p3d_weights_io PUBLIC p3d_engine nlohmann_json::nlohmann_json)

file(GLOB P3D_LAYERS_SRC CONFIGURE_DEPENDS layers/*.cpp)
add_library(p3d_layers STATIC ${P3D_LAYERS_SRC})
target_link_libraries(p3d_layers PUBLIC p3d_engine p3d_weights_io)

# Model graphs (bev, dino, pro3d) and the data formats they read. Links no tool.
file(GLOB_RECURSE P3D_MODELS_SRC CONFIGURE_DEPENDS pro3d/models/*.cpp)
add_library(p3d_models STATIC ${P3D_MODELS_SRC})
target_link_libraries(p3d_models PUBLIC p3d_layers ${OpenCV_LIBS})
target_include_directories(p3d_models SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

# The public C++ API (pro3d/api/pro3d.h): pimpl types over the models.
file(GLOB P3D_API_SRC CONFIGURE_DEPENDS pro3d/api/*.cpp)
add_library(p3d_api STATIC ${P3D_API_SRC})
target_link_libraries(p3d_api PUBLIC p3d_models)

# Tools: SynRoad, the evaluator, the golden runner (and what else the CLI needs beyond a model).
file(GLOB_RECURSE P3D_TOOLS_SRC CONFIGURE_DEPENDS pro3d/tools/*.cpp)
add_library(p3d_tools STATIC ${P3D_TOOLS_SRC})
target_link_libraries(p3d_tools PUBLIC p3d_models)

file(GLOB P3D_CLI_SRC CONFIGURE_DEPENDS pro3d/cli/*.cpp)
add_executable(pro3d ${P3D_CLI_SRC})
target_link_libraries(pro3d PRIVATE p3d_api p3d_tools CLI11::CLI11)

include(cmake/install.cmake)

if(P3D_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(P3D_BUILD_BENCH)
  add_subdirectory(bench)
endif()
