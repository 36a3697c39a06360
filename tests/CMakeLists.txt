# One executable per tests/test_*.cpp (so one broken area never hides the others), all sharing
# one compiled Catch2 main. Each is a ctest test; tags select subsets ([kernel] [layer] ...).
add_library(p3d_catch_main OBJECT catch_main.cpp)
target_link_libraries(p3d_catch_main PUBLIC p3d_api p3d_tools)
target_include_directories(p3d_catch_main PUBLIC /usr/include/catch2)

file(GLOB P3D_TEST_SRC CONFIGURE_DEPENDS test_*.cpp)
foreach(src ${P3D_TEST_SRC})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src} $<TARGET_OBJECTS:p3d_catch_main>)
  target_link_libraries(${name} PRIVATE p3d_catch_main p3d_api p3d_tools)
  add_test(NAME ${name} COMMAND ${name} --order rand --rng-seed 1234
           WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
  set_tests_properties(${name} PROPERTIES ENVIRONMENT
    "P3D_SOURCE_DIR=${CMAKE_SOURCE_DIR};P3D_BINARY_DIR=${CMAKE_BINARY_DIR};P3D_CLI=$<TARGET_FILE:pro3d>")
endforeach()

# Tests that drive the CLI binary or the Python reference are scripts in tests/*.sh.
file(GLOB P3D_TEST_SH CONFIGURE_DEPENDS *.sh)
foreach(sh ${P3D_TEST_SH})
  get_filename_component(name ${sh} NAME_WE)
  add_test(NAME ${name} COMMAND bash ${sh} WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
  set_tests_properties(${name} PROPERTIES LABELS script)
  set_tests_properties(${name} PROPERTIES ENVIRONMENT
    "P3D_SOURCE_DIR=${CMAKE_SOURCE_DIR};P3D_BINARY_DIR=${CMAKE_BINARY_DIR};P3D_CLI=$<TARGET_FILE:pro3d>")
endforeach()

# The public-API case (tests/bevgeom/make_api_case.py: tiny Pro3D weights, frames, prompts),
# written once per build tree and shared by the API tests and the short soak run.
add_test(NAME api_case_setup
         COMMAND /usr/bin/python3 ${CMAKE_SOURCE_DIR}/tests/bevgeom/make_api_case.py ${CMAKE_BINARY_DIR}/api_case
         WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
set_tests_properties(api_case_setup PROPERTIES FIXTURES_SETUP api_case LABELS script
  ENVIRONMENT "PYTHONPATH=${CMAKE_SOURCE_DIR}/reference")
set_tests_properties(test_api_concurrency test_api_alloc PROPERTIES FIXTURES_REQUIRED api_case)
# 200 frames through the soak bench: fails on a heap allocation after warm-up, RSS growth beyond
# 4 MB or an output that changes for the same input (bench/bench_soak.cpp; no timing check).
if(P3D_BUILD_BENCH)
  add_test(NAME soak_short
           COMMAND $<TARGET_FILE:bench_soak> --case ${CMAKE_BINARY_DIR}/api_case --frames 200 --report 100 --check
           WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
  set_tests_properties(soak_short PROPERTIES FIXTURES_REQUIRED api_case)
endif()
