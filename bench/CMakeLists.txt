# One executable per bench/bench_*.cpp.
file(GLOB P3D_BENCH_SRC CONFIGURE_DEPENDS bench_*.cpp)
foreach(src ${P3D_BENCH_SRC})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src} common.cpp)
  target_link_libraries(${name} PRIVATE p3d_api p3d_tools)
  target_compile_definitions(${name} PRIVATE P3D_BENCH_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
endforeach()
