# A consumer of an installed boundtree:
#   cmake -S . -B build -DCMAKE_INSTALL_PREFIX=$HOME/.local && cmake --build build -j && cmake --install build
#   cmake -S examples/cpp -B build-example -DCMAKE_PREFIX_PATH=$HOME/.local && cmake --build build-example
cmake_minimum_required(VERSION 3.24)
project(boundtree_example LANGUAGES CXX)
find_package(boundtree 0.1 CONFIG REQUIRED)
add_executable(build_and_trace build_and_trace.cpp)
target_link_libraries(build_and_trace PRIVATE boundtree::boundtree)
