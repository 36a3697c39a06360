# libFuzzer harnesses, one per input parser (docs/reliability.md "Fuzzing"; scripts/fuzz.sh runs
# them). Configured by the top-level CMakeLists.txt when P3D_FUZZ=ON (clang++ only), in a build
# dir of its own (build-fuzz): the harnesses compile only the reader sources they exercise, with
# ASan + UBSan (-fno-sanitize-recover) and libFuzzer's coverage instrumentation.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "P3D_FUZZ=ON needs clang++ (libFuzzer): cmake -DCMAKE_CXX_COMPILER=clang++ ...")
endif()
set(P3D_FUZZ_FLAGS -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all)

# The readers and what they link against (no kernels, layers or model graphs).
add_library(p3d_fuzz_readers STATIC
  ${CMAKE_SOURCE_DIR}/engine/tensor.cpp ${CMAKE_SOURCE_DIR}/engine/parallel.cpp
  ${CMAKE_SOURCE_DIR}/weights_io/mapped_file.cpp ${CMAKE_SOURCE_DIR}/weights_io/tensor_file.cpp
  ${CMAKE_SOURCE_DIR}/weights_io/atomic_file.cpp
  ${CMAKE_SOURCE_DIR}/weights_io/weight_store.cpp
  ${CMAKE_SOURCE_DIR}/pro3d/models/data/camera.cpp ${CMAKE_SOURCE_DIR}/pro3d/models/data/mat.cpp
  ${CMAKE_SOURCE_DIR}/pro3d/models/data/mat_f32.cpp
  ${CMAKE_SOURCE_DIR}/pro3d/models/data/labels.cpp ${CMAKE_SOURCE_DIR}/pro3d/models/data/image_io.cpp
  ${CMAKE_SOURCE_DIR}/pro3d/models/data/pil_resize.cpp
  ${CMAKE_SOURCE_DIR}/pro3d/models/pro3d/prompts.cpp ${CMAKE_SOURCE_DIR}/pro3d/models/pro3d/config.cpp
  ${CMAKE_SOURCE_DIR}/pro3d/models/bev/model_config.cpp ${CMAKE_SOURCE_DIR}/pro3d/models/bev/preprocess.cpp
  ${CMAKE_SOURCE_DIR}/pro3d/models/dino/config.cpp
  ${CMAKE_SOURCE_DIR}/pro3d/tools/eval/kitti_eval.cpp ${CMAKE_SOURCE_DIR}/pro3d/tools/eval/coco_eval.cpp
  ${CMAKE_SOURCE_DIR}/pro3d/tools/eval/iou.cpp)
target_compile_options(p3d_fuzz_readers PUBLIC ${P3D_FUZZ_FLAGS} -fsanitize=fuzzer-no-link)
target_link_options(p3d_fuzz_readers PUBLIC -fsanitize=address,undefined)
target_link_libraries(p3d_fuzz_readers PUBLIC p3d_flags nlohmann_json::nlohmann_json ${OpenCV_LIBS})
target_include_directories(p3d_fuzz_readers SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

set(P3D_FUZZ_TARGETS weights config calib labels prompts eval image)
foreach(name ${P3D_FUZZ_TARGETS})
  add_executable(fuzz_${name} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_${name}.cpp)
  target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(fuzz_${name} PRIVATE p3d_fuzz_readers)
endforeach()
list(TRANSFORM P3D_FUZZ_TARGETS PREPEND fuzz_)
add_custom_target(fuzz_harnesses DEPENDS ${P3D_FUZZ_TARGETS})
