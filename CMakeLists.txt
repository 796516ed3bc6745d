cmake_minimum_required(VERSION 3.25)
project(h3dkit VERSION 0.1.0 LANGUAGES CXX)

# One library per module; the data flows one way (pipeline.md section 5):
#   formats -> converters -> mapper -> validate -> sim    (diffusion feeds converters' inputs)
# with nn (the one neural-network core) on the ground floor beside formats. A module links only
# modules to its left; tests/check_layering.cmake enforces it on the includes.

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(H3D_BUILD_TESTS "Build the test suite" ON)
option(H3D_BUILD_BENCH "Build the Google Benchmark binaries" ON)
option(H3D_CORE_ONLY "Build only the core modules (formats, nn, converters, diffusion) and their tests" OFF)
set(H3D_SANITIZE "" CACHE STRING "Sanitizers to build with, e.g. address,undefined")
option(H3D_BUILD_PYTHON "Build the h3dkit Python module where pybind11 and Python's headers are found" ON)

find_program(H3D_CCACHE ccache)
if(H3D_CCACHE)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${H3D_CCACHE})
endif()

add_library(h3d_warnings INTERFACE)
target_compile_options(h3d_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
                                              -Wno-sign-conversion -Wnon-virtual-dtor)
# sqrt and friends never need to set errno here; without it the compiler emits no error branch.
add_compile_options(-fno-math-errno)
if(H3D_SANITIZE)
  add_compile_options(-fsanitize=${H3D_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${H3D_SANITIZE})
endif()

# The Python module (python/) links the libraries into a shared object: they are then compiled as
# position-independent code, without semantic interposition (calls inside a library stay direct).
set(H3D_WITH_PYTHON OFF)
if(H3D_BUILD_PYTHON)
  # Debian's interpreter (whose python3-numpy the tests use), unless told otherwise.
  if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
    set(Python3_EXECUTABLE /usr/bin/python3)
  endif()
  find_package(Python3 3.9 COMPONENTS Interpreter Development.Module)
  if(Python3_FOUND)
    find_package(pybind11 2.6 CONFIG)
  endif()
  if(Python3_FOUND AND pybind11_FOUND)
    set(H3D_WITH_PYTHON ON)
    set(CMAKE_POSITION_INDEPENDENT_CODE ON)
    add_compile_options(-fno-semantic-interposition)
  else()
    message(STATUS "h3dkit Python module: not built (needs python3-dev and pybind11-dev: scripts/setup.sh)")
  endif()
endif()

find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 2.1 REQUIRED)

# The project's own headers are included as "formats/npy.hpp", "converters/features.hpp", ...
set(H3D_ROOT ${CMAKE_CURRENT_SOURCE_DIR})
set(H3D_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/data)
include(cmake/h3d_module.cmake)

add_subdirectory(formats)
add_subdirectory(nn)
add_subdirectory(converters)
# diffusion (Eigen only) is part of the core, so that the sanitizer build runs its tests.
add_subdirectory(diffusion)
if(NOT H3D_CORE_ONLY)
  add_subdirectory(mapper)
  add_subdirectory(validate)
  add_subdirectory(sim)
endif()
add_subdirectory(cli)
if(H3D_WITH_PYTHON)
  add_subdirectory(python)
endif()

if(H3D_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
