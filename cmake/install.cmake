# `cmake --install BUILD --prefix P` installs the public API: include/pro3d/api/{pro3d.h,version.h},
# lib/libpro3d.a (the engine's static libraries merged into one archive, no recompilation), the
# `pro3d` CLI, and lib/cmake/Pro3D/Pro3DConfig.cmake + Pro3DConfigVersion.cmake:
# find_package(Pro3D) gives the imported target Pro3D::pro3d (links OpenMP and OpenCV).
# No shared library: the engine is built without -fPIC, and a second PIC build would double the
# compile time. tests/install_consumer.sh builds a consumer project against an installed prefix.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

set(P3D_MERGED ${CMAKE_BINARY_DIR}/libpro3d.a)
set(P3D_MRI "create ${P3D_MERGED}\n")
foreach(lib p3d_api p3d_models p3d_layers p3d_weights_io p3d_engine)
  string(APPEND P3D_MRI "addlib $<TARGET_FILE:${lib}>\n")
endforeach()
string(APPEND P3D_MRI "save\nend\n")
file(GENERATE OUTPUT ${CMAKE_BINARY_DIR}/libpro3d.mri CONTENT "${P3D_MRI}")
add_custom_command(OUTPUT ${P3D_MERGED}
  COMMAND ${CMAKE_COMMAND} -E rm -f ${P3D_MERGED}
  COMMAND ${CMAKE_AR} -M < ${CMAKE_BINARY_DIR}/libpro3d.mri
  DEPENDS p3d_api p3d_models p3d_layers p3d_weights_io p3d_engine ${CMAKE_BINARY_DIR}/libpro3d.mri
  COMMENT "merging the engine libraries into libpro3d.a" VERBATIM)
add_custom_target(pro3d_package ALL DEPENDS ${P3D_MERGED})

install(FILES pro3d/api/pro3d.h ${CMAKE_BINARY_DIR}/include/pro3d/api/version.h
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/pro3d/api)
install(FILES ${P3D_MERGED} DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS pro3d RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
file(WRITE ${CMAKE_BINARY_DIR}/Pro3DConfig.cmake.in [=[
@PACKAGE_INIT@
include(CMakeFindDependencyMacro)
find_dependency(OpenMP)
find_dependency(OpenCV 4 COMPONENTS core imgproc imgcodecs)
if(NOT TARGET Pro3D::pro3d)
  add_library(Pro3D::pro3d STATIC IMPORTED)
  set_target_properties(Pro3D::pro3d PROPERTIES
    IMPORTED_LOCATION "@PACKAGE_CMAKE_INSTALL_LIBDIR@/libpro3d.a"
    INTERFACE_INCLUDE_DIRECTORIES "@PACKAGE_CMAKE_INSTALL_INCLUDEDIR@"
    INTERFACE_COMPILE_FEATURES cxx_std_20
    INTERFACE_LINK_LIBRARIES "OpenMP::OpenMP_CXX;${OpenCV_LIBS}"
    INTERFACE_LINK_OPTIONS "-Wl,-u,p3d_cpu_features_checked")
endif()
]=])
configure_package_config_file(${CMAKE_BINARY_DIR}/Pro3DConfig.cmake.in ${CMAKE_BINARY_DIR}/Pro3DConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/Pro3D
  PATH_VARS CMAKE_INSTALL_LIBDIR CMAKE_INSTALL_INCLUDEDIR)
write_basic_package_version_file(${CMAKE_BINARY_DIR}/Pro3DConfigVersion.cmake COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_BINARY_DIR}/Pro3DConfig.cmake ${CMAKE_BINARY_DIR}/Pro3DConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/Pro3D)
