cmake_minimum_required(VERSION 3.24)
project(boundtree VERSION 0.1.0 LANGUAGES CXX)

# ---- options -------------------------------------------------------------------------------
set(BOUNDTREE_CUDA AUTO CACHE STRING "Build the CUDA backend: AUTO (if nvcc is found), ON or OFF")
set_property(CACHE BOUNDTREE_CUDA PROPERTY STRINGS AUTO ON OFF)
option(BOUNDTREE_TESTS "Build the C++ tests (GoogleTest)" ON)
option(BOUNDTREE_PYTHON "Build the Python module (nanobind)" OFF)
# Off inside pip/scikit-build-core builds: a wheel carries the Python module, not the C++ package.
if(DEFINED SKBUILD)
  set(_install_default OFF)
else()
  set(_install_default ON)
endif()
option(BOUNDTREE_INSTALL "Install the C++ libraries, headers and the CMake package (find_package(boundtree))" ${_install_default})
option(BOUNDTREE_PTXAS_REPORT "Print each CUDA kernel's registers and local frame (-Xptxas -v; scripts/kernel_frames.py reads the build log)" OFF)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

# ---- CUDA ----------------------------------------------------------------------------------
set(BOUNDTREE_HAS_CUDA OFF)
if(NOT BOUNDTREE_CUDA STREQUAL "OFF")
  include(CheckLanguage)
  check_language(CUDA)
  if(CMAKE_CUDA_COMPILER)
    if(NOT DEFINED CMAKE_CUDA_ARCHITECTURES)
      set(CMAKE_CUDA_ARCHITECTURES 90)  # H100/H200; override with -DCMAKE_CUDA_ARCHITECTURES=...
    endif()
    enable_language(CUDA)
    find_package(CUDAToolkit REQUIRED)
    set(BOUNDTREE_HAS_CUDA ON)
  elseif(BOUNDTREE_CUDA STREQUAL "ON")
    message(FATAL_ERROR "BOUNDTREE_CUDA=ON but no CUDA compiler was found")
  endif()
endif()
message(STATUS "boundtree: CUDA backend ${BOUNDTREE_HAS_CUDA}")

# ---- CCCL (Thrust/CUB/libcu++) for both backends --------------------------------------------
# From the CUDA toolkit where there is one, else from the nvidia-cuda-cccl wheel pinned in
# requirements-dev.txt (a CPU-only machine needs no toolkit), looked up with the Python the
# build was given (Python_EXECUTABLE: the venv's, or scikit-build-core's), else python3.
# BOUNDTREE_CCCL_INCLUDE may point at any CCCL include directory.
set(BOUNDTREE_CCCL_INCLUDE "" CACHE PATH "CCCL include directory (holds thrust/, cub/, cuda/)")
if(NOT BOUNDTREE_CCCL_INCLUDE)
  set(_cccl_hints)
  if(CUDAToolkit_INCLUDE_DIRS)
    foreach(d ${CUDAToolkit_INCLUDE_DIRS})
      list(APPEND _cccl_hints "${d}/cccl" "${d}")
    endforeach()
  endif()
  set(_cccl_python python3)
  if(Python_EXECUTABLE)
    set(_cccl_python "${Python_EXECUTABLE}")
  endif()
  execute_process(COMMAND "${_cccl_python}" -c "import os,nvidia.cu13 as m;print(os.path.join(list(m.__path__)[0],'include','cccl'))"
                  OUTPUT_VARIABLE _wheel_cccl OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  list(APPEND _cccl_hints /usr/local/cuda/include/cccl /usr/local/cuda/include ${_wheel_cccl})
  find_path(_cccl_found thrust/version.h HINTS ${_cccl_hints} NO_DEFAULT_PATH)
  if(_cccl_found)
    set(BOUNDTREE_CCCL_INCLUDE ${_cccl_found} CACHE PATH "CCCL include directory" FORCE)
  endif()
endif()
if(NOT BOUNDTREE_CCCL_INCLUDE)
  message(FATAL_ERROR "CCCL (Thrust) headers not found: install the CUDA toolkit or "
                      "`pip install -r requirements-dev.txt` (nvidia-cuda-cccl) into the Python given as "
                      "Python_EXECUTABLE, or pass -DBOUNDTREE_CCCL_INCLUDE=<dir>")
endif()
message(STATUS "boundtree: CCCL from ${BOUNDTREE_CCCL_INCLUDE}")

find_package(OpenMP REQUIRED COMPONENTS CXX)
include(GNUInstallDirs)

# Builders must give the same tree on every backend: no FMA contraction, no fast-math.
set(BOUNDTREE_CXX_FLAGS -ffp-contract=off -fno-fast-math)

# ---- sources -------------------------------------------------------------------------------
# src/{exec,kdtree,bvh,trace,mesh}/*.cpp hold code compiled once per backend; files ending in
# _host.cpp (and everything in memory/, scene/, api/) are host-only and compiled once.
set(_backend_dirs exec kdtree bvh trace mesh)
set(BACKEND_SOURCES)
set(HOST_SOURCES)
foreach(d ${_backend_dirs})
  file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/${d}/*.cpp)
  foreach(f ${_srcs})
    if(f MATCHES "_host\\.cpp$")
      list(APPEND HOST_SOURCES ${f})
    else()
      list(APPEND BACKEND_SOURCES ${f})
    endif()
  endforeach()
endforeach()
file(GLOB _host_srcs CONFIGURE_DEPENDS
  ${CMAKE_CURRENT_SOURCE_DIR}/src/memory/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/src/scene/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/src/api/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/src/core/*.cpp)
list(APPEND HOST_SOURCES ${_host_srcs})

# The public headers (include/boundtree) need nothing else; src/ and CCCL are for the library's
# own units and tests, so an installed package exports only include/.
set(_includes $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/src>
              $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
set(_cccl_includes $<BUILD_INTERFACE:${BOUNDTREE_CCCL_INCLUDE}>)

# CPU backend: g++ + Thrust's OpenMP system.
add_library(boundtree_cpu STATIC ${BACKEND_SOURCES})
target_include_directories(boundtree_cpu PUBLIC ${_includes})
target_include_directories(boundtree_cpu SYSTEM PUBLIC ${_cccl_includes})
# Thrust's system choice must not leak into the CUDA target (they link each other).
set(BOUNDTREE_OMP_DEFS THRUST_DEVICE_SYSTEM=THRUST_DEVICE_SYSTEM_OMP THRUST_HOST_SYSTEM=THRUST_HOST_SYSTEM_CPP)
target_compile_definitions(boundtree_cpu PRIVATE ${BOUNDTREE_OMP_DEFS})
target_compile_options(boundtree_cpu PRIVATE ${BOUNDTREE_CXX_FLAGS})
# The CPU backend's small-node SAH is popcount-bound: x86-64-v2 (POPCNT, SSE4.2: every x86-64
# CPU since 2009) makes a count one instruction instead of a SWAR sequence (kd "small: SAH"
# 21-26% faster on the 2-core development VM). It has no FMA, so the trees stay the CUDA
# backend's bit for bit. -DBOUNDTREE_CPU_ARCH= (empty) builds for any x86-64.
set(BOUNDTREE_CPU_ARCH "x86-64-v2" CACHE STRING "-march level of the CPU backend on x86-64 (empty: the compiler's default)")
if(BOUNDTREE_CPU_ARCH AND CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag(-march=${BOUNDTREE_CPU_ARCH} BOUNDTREE_CPU_ARCH_SUPPORTED)
  if(BOUNDTREE_CPU_ARCH_SUPPORTED)
    target_compile_options(boundtree_cpu PRIVATE -march=${BOUNDTREE_CPU_ARCH})
  endif()
endif()
target_link_libraries(boundtree_cpu PUBLIC OpenMP::OpenMP_CXX)

# CUDA backend: the same files through generated .cu units, one per module directory (fewest
# CCCL header parses: quickest on a few cores) or, with BOUNDTREE_CUDA_UNITS=file, one per
# source (quickest wall time on many cores; scripts/gpu-check uses it).
set(BOUNDTREE_CUDA_UNITS module CACHE STRING "CUDA translation units: module (one per src/ directory) or file (one per source)")
set_property(CACHE BOUNDTREE_CUDA_UNITS PROPERTY STRINGS module file)
# A libboundtree_cuda.a compiled elsewhere from these very sources (scripts/pack-device-carry
# --prebuilt: the GPU machine then links it instead of spending its call compiling it).
set(BOUNDTREE_CUDA_PREBUILT "" CACHE FILEPATH "A prebuilt libboundtree_cuda.a of these sources to link instead of compiling the CUDA backend")
if(BOUNDTREE_HAS_CUDA AND BOUNDTREE_CUDA_PREBUILT)
  if(NOT EXISTS "${BOUNDTREE_CUDA_PREBUILT}")
    message(FATAL_ERROR "BOUNDTREE_CUDA_PREBUILT: ${BOUNDTREE_CUDA_PREBUILT} does not exist")
  endif()
  message(STATUS "boundtree: CUDA backend prebuilt, ${BOUNDTREE_CUDA_PREBUILT}")
  add_library(boundtree_cuda STATIC IMPORTED GLOBAL)
  set_target_properties(boundtree_cuda PROPERTIES IMPORTED_LOCATION "${BOUNDTREE_CUDA_PREBUILT}")
  target_link_libraries(boundtree_cuda INTERFACE CUDA::cudart_static $<TARGET_NAME:boundtree>)
elseif(BOUNDTREE_HAS_CUDA)
  if(NOT BOUNDTREE_CUDA_UNITS MATCHES "^(module|file)$")
    message(FATAL_ERROR "BOUNDTREE_CUDA_UNITS is '${BOUNDTREE_CUDA_UNITS}': use module or file")
  endif()
  set(_cuda_units)
  foreach(d ${_backend_dirs})
    set(_body "// generated by CMake: the ${d} module compiled for the CUDA backend\n")
    foreach(f ${BACKEND_SOURCES})
      if(f MATCHES "/src/${d}/")
        if(BOUNDTREE_CUDA_UNITS STREQUAL "file")
          get_filename_component(_name ${f} NAME_WE)
          set(_unit ${CMAKE_CURRENT_BINARY_DIR}/cuda_units/${d}/${_name}.cu)
          file(CONFIGURE OUTPUT ${_unit} CONTENT "// generated by CMake: ${_name} compiled for the CUDA backend\n#include \"${f}\"\n")
          list(APPEND _cuda_units ${_unit})
        else()
          string(APPEND _body "#include \"${f}\"\n")
        endif()
      endif()
    endforeach()
    if(NOT BOUNDTREE_CUDA_UNITS STREQUAL "file")
      set(_unit ${CMAKE_CURRENT_BINARY_DIR}/cuda_units/${d}.cu)
      file(CONFIGURE OUTPUT ${_unit} CONTENT "${_body}")
      list(APPEND _cuda_units ${_unit})
    endif()
  endforeach()
  add_library(boundtree_cuda STATIC ${_cuda_units})
  target_include_directories(boundtree_cuda PUBLIC ${_includes})
  target_include_directories(boundtree_cuda SYSTEM PUBLIC ${_cccl_includes})
  target_compile_definitions(boundtree_cuda PRIVATE BOUNDTREE_CUDA_BACKEND=1)
  target_compile_options(boundtree_cuda PRIVATE
    $<$<COMPILE_LANGUAGE:CUDA>:--extended-lambda --expt-relaxed-constexpr --fmad=false -Xcompiler=-ffp-contract=off>)
  if(BOUNDTREE_PTXAS_REPORT)
    target_compile_options(boundtree_cuda PRIVATE $<$<COMPILE_LANGUAGE:CUDA>:-Xptxas=-v>)
  endif()
  set_target_properties(boundtree_cuda PROPERTIES CUDA_SEPARABLE_COMPILATION OFF CUDA_RESOLVE_DEVICE_SYMBOLS OFF)
  target_link_libraries(boundtree_cuda PUBLIC CUDA::cudart_static)
endif()

# Host library: pool, scenes, API dispatch, reference builders.
add_library(boundtree STATIC ${HOST_SOURCES})
target_include_directories(boundtree PUBLIC ${_includes})
target_compile_options(boundtree PRIVATE ${BOUNDTREE_CXX_FLAGS})
target_compile_definitions(boundtree PRIVATE ${BOUNDTREE_OMP_DEFS})
target_link_libraries(boundtree PUBLIC boundtree_cpu)
if(BOUNDTREE_HAS_CUDA)
  target_compile_definitions(boundtree PRIVATE BOUNDTREE_HAS_CUDA=1)
  target_link_libraries(boundtree PUBLIC boundtree_cuda)
endif()
# The backends call back into the pool and errors of the host library.
target_link_libraries(boundtree_cpu PUBLIC $<TARGET_NAME:boundtree>)
if(BOUNDTREE_HAS_CUDA AND NOT BOUNDTREE_CUDA_PREBUILT)  # (the prebuilt one links it above)
  target_link_libraries(boundtree_cuda PUBLIC $<TARGET_NAME:boundtree>)
endif()

# ---- C++ package: find_package(boundtree) -> boundtree::boundtree (examples/cpp) -------------
if(BOUNDTREE_INSTALL AND NOT BOUNDTREE_CUDA_PREBUILT)  # (a prebuilt CUDA library is the GPU check's, not a package's)
  include(CMakePackageConfigHelpers)
  set(_targets boundtree boundtree_cpu)
  if(BOUNDTREE_HAS_CUDA)
    list(APPEND _targets boundtree_cuda)
  endif()
  install(TARGETS ${_targets} EXPORT boundtreeTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
  install(DIRECTORY include/boundtree DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  set(_pkg_dir ${CMAKE_INSTALL_LIBDIR}/cmake/boundtree)
  install(EXPORT boundtreeTargets NAMESPACE boundtree:: DESTINATION ${_pkg_dir})
  configure_package_config_file(cmake/boundtreeConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/boundtreeConfig.cmake
                                INSTALL_DESTINATION ${_pkg_dir})
  write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/boundtreeConfigVersion.cmake
                                   COMPATIBILITY SameMinorVersion)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/boundtreeConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/boundtreeConfigVersion.cmake
          DESTINATION ${_pkg_dir})
endif()

# ---- tests ---------------------------------------------------------------------------------
if(BOUNDTREE_TESTS)
  find_package(GTest QUIET)
  if(GTest_FOUND)
    enable_testing()
    file(GLOB _test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/cpp/*.cpp)
    # The backend sources once more, with the warp-cooperative GPU code run by 32 host threads
    # per item (tests/cpp/warp_emulation.h): whole builds compared with the CPU backend's.
    add_library(boundtree_warp_emulation STATIC ${BACKEND_SOURCES})
    target_include_directories(boundtree_warp_emulation PUBLIC ${_includes})
    target_include_directories(boundtree_warp_emulation SYSTEM PUBLIC ${BOUNDTREE_CCCL_INCLUDE})
    target_compile_definitions(boundtree_warp_emulation PRIVATE ${BOUNDTREE_OMP_DEFS} BOUNDTREE_WARP_EMULATION=1)
    target_compile_options(boundtree_warp_emulation PRIVATE ${BOUNDTREE_CXX_FLAGS}
      -include ${CMAKE_CURRENT_SOURCE_DIR}/tests/cpp/warp_emulation.h)
    target_link_libraries(boundtree_warp_emulation PUBLIC OpenMP::OpenMP_CXX)
    add_executable(boundtree_tests ${_test_srcs})
    target_link_libraries(boundtree_tests PRIVATE boundtree boundtree_warp_emulation GTest::gtest GTest::gtest_main)
    target_compile_definitions(boundtree_tests PRIVATE ${BOUNDTREE_OMP_DEFS})
    target_compile_options(boundtree_tests PRIVATE ${BOUNDTREE_CXX_FLAGS})
    target_compile_definitions(boundtree_tests PRIVATE
      BOUNDTREE_SCENES_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../shared/scenes")
    include(GoogleTest)
    gtest_discover_tests(boundtree_tests DISCOVERY_TIMEOUT 60)
  else()
    message(STATUS "boundtree: GoogleTest not found, C++ tests skipped")
  endif()
endif()

# ---- Python module -------------------------------------------------------------------------
if(BOUNDTREE_PYTHON)
  find_package(Python 3.9 COMPONENTS Interpreter Development.Module REQUIRED)
  execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
  find_package(nanobind CONFIG REQUIRED)
  file(GLOB _py_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/src/*.cpp)
  nanobind_add_module(_core NB_STATIC ${_py_srcs})
  target_link_libraries(_core PRIVATE boundtree)
  target_compile_definitions(_core PRIVATE ${BOUNDTREE_OMP_DEFS})
  if(BOUNDTREE_HAS_CUDA)
    target_compile_definitions(_core PRIVATE BOUNDTREE_HAS_CUDA=1)
  endif()
  if(DEFINED SKBUILD)  # the wheel's module; a plain install is the C++ package only
    install(TARGETS _core LIBRARY DESTINATION boundtree)
  endif()
endif()
