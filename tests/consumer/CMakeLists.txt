# A program outside the project that uses the installed engine: find_package(Pro3D), one header.
cmake_minimum_required(VERSION 3.25)
project(pro3d_consumer LANGUAGES CXX)
find_package(Pro3D 0.5 REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE Pro3D::pro3d)
