# pro3d/ (models, API, tools, the pro3d CLI) in an aarch64 cross build, against Debian's arm64
# OpenCV unpacked into P3D_ARM_SYSROOT by scripts/setup_arm_opencv.sh (docs/arm.md "pro3d/ on
# ARM"). Included from cmake/engine_only.cmake after the engine libraries; the same sources as the
# x86 build's targets in CMakeLists.txt. Without P3D_ARM_SYSROOT the ARM build stays engine-only.
set(P3D_SYSROOT_LIB ${P3D_ARM_SYSROOT}/usr/lib/aarch64-linux-gnu)
set(P3D_OPENCV_INC ${P3D_ARM_SYSROOT}/usr/include/opencv4)
if(NOT EXISTS ${P3D_OPENCV_INC}/opencv2/core.hpp)
  message(FATAL_ERROR "P3D_ARM_SYSROOT=${P3D_ARM_SYSROOT} holds no arm64 OpenCV: scripts/setup_arm_opencv.sh")
endif()
if(NOT EXISTS /usr/include/CLI/CLI.hpp)
  message(FATAL_ERROR "libcli11-dev (Debian, header-only) is needed: scripts/setup.sh")
endif()
file(CREATE_LINK /usr/include/CLI ${P3D_HOST_HEADERS}/CLI SYMBOLIC)

# Debian's OpenCVConfig.cmake comes with libopencv-dev, which pulls every OpenCV module: the four
# libraries pro3d/ uses are imported one by one instead.
add_library(p3d_opencv INTERFACE)
target_include_directories(p3d_opencv SYSTEM INTERFACE ${P3D_OPENCV_INC})
foreach(m core imgproc imgcodecs videoio)
  if(NOT EXISTS ${P3D_SYSROOT_LIB}/libopencv_${m}.so)
    message(FATAL_ERROR "${P3D_SYSROOT_LIB}/libopencv_${m}.so missing: scripts/setup_arm_opencv.sh")
  endif()
  target_link_libraries(p3d_opencv INTERFACE ${P3D_SYSROOT_LIB}/libopencv_${m}.so)
endforeach()
# The libraries OpenCV needs (gdal, tbb, ffmpeg, ...; a few, e.g. armadillo, in usr/lib) are
# resolved in the sysroot at link time; at
# run time by the box's own libraries, or under qemu by `qemu-aarch64 -L ${P3D_ARM_SYSROOT}`.
target_link_options(p3d_opencv INTERFACE
  "LINKER:-rpath-link,${P3D_SYSROOT_LIB}:${P3D_ARM_SYSROOT}/lib/aarch64-linux-gnu:${P3D_ARM_SYSROOT}/usr/lib")

# pro3d/api/version.h; only on the pro3d/ targets, so that the engine objects keep the engine-only
# build's flags (and its ccache entries).
configure_file(pro3d/api/version.h.in ${CMAKE_BINARY_DIR}/include/pro3d/api/version.h @ONLY)

file(GLOB_RECURSE P3D_MODELS_SRC CONFIGURE_DEPENDS pro3d/models/*.cpp)
add_library(p3d_models STATIC ${P3D_MODELS_SRC})
target_link_libraries(p3d_models PUBLIC p3d_layers p3d_opencv)
target_include_directories(p3d_models PUBLIC ${CMAKE_BINARY_DIR}/include)

file(GLOB P3D_API_SRC CONFIGURE_DEPENDS pro3d/api/*.cpp)
add_library(p3d_api STATIC ${P3D_API_SRC})
target_link_libraries(p3d_api PUBLIC p3d_models)

file(GLOB_RECURSE P3D_TOOLS_SRC CONFIGURE_DEPENDS pro3d/tools/*.cpp)
add_library(p3d_tools STATIC ${P3D_TOOLS_SRC})
target_link_libraries(p3d_tools PUBLIC p3d_models)

file(GLOB P3D_CLI_SRC CONFIGURE_DEPENDS pro3d/cli/*.cpp)
add_executable(pro3d ${P3D_CLI_SRC})
target_link_libraries(pro3d PRIVATE p3d_api p3d_tools p3d_host_headers)
message(STATUS "pro3d: pro3d/ and the pro3d CLI against the arm64 OpenCV in ${P3D_ARM_SYSROOT}")
# No build-tree RPATH into the sysroot (cmake would add one for the full library paths): on the
# box the system's OpenCV is found by the loader, under qemu through -L.
set_target_properties(pro3d PROPERTIES SKIP_BUILD_RPATH ON)
