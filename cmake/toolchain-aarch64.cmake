# Cross toolchain for aarch64 Linux with Debian's cross packages (scripts/setup_arm.sh installs
# them): g++-aarch64-linux-gnu, libstdc++/libgomp arm64-cross. Use with
#   cmake -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-aarch64.cmake -DP3D_ARCH=armv8.2 ...
# Binaries run on the target, or here under qemu-aarch64 with QEMU_LD_PREFIX=/usr/aarch64-linux-gnu.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
set(CMAKE_FIND_ROOT_PATH /usr/aarch64-linux-gnu)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)
# ctest runs the test binaries through qemu when it is installed (the build host is x86-64), as
# the CPU model P3D_QEMU_CPU (default cortex-a76: has fp16 and dotprod, as armv8.2 builds need).
find_program(P3D_QEMU_AARCH64 qemu-aarch64)
set(P3D_QEMU_CPU "cortex-a76" CACHE STRING "qemu-aarch64 -cpu model that ctest runs the tests on")
if(P3D_QEMU_AARCH64)
  set(CMAKE_CROSSCOMPILING_EMULATOR ${P3D_QEMU_AARCH64} -L /usr/aarch64-linux-gnu -cpu ${P3D_QEMU_CPU})
endif()
