# Tests: unit (per module), conformance (vs ../shared/reference), interop (Debian's python3-numpy as a
# peer), robustness (damaged files), end-to-end. Tests needing ../shared/reference skip where it is absent.
find_package(GTest REQUIRED)
include(GoogleTest)

get_filename_component(H3D_REFERENCE_DIR "${H3D_ROOT}/../shared/reference" ABSOLUTE)
set(H3D_TEST_ENV
    "H3D_REFERENCE_DIR=${H3D_REFERENCE_DIR}"
    "H3D_BIN=$<TARGET_FILE:h3d>"
    "H3D_DATA=${H3D_DATA_DIR}"
    "H3D_SOURCE_DIR=${H3D_ROOT}"
    "H3D_TEST_TMP=${CMAKE_CURRENT_BINARY_DIR}/tmp"
    "H3D_BUILD_DIR=${CMAKE_BINARY_DIR}"
    "H3D_MODULE_DIR=${H3D_MODULE_DIR}"
    "H3D_CMAKE=${CMAKE_COMMAND}")
find_program(H3D_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)

add_library(h3d_test_support STATIC support/test_support.cpp)
target_include_directories(h3d_test_support PUBLIC ${H3D_ROOT})
target_link_libraries(h3d_test_support PUBLIC h3d::formats GTest::gtest)
# The same settings compiled in, so that GoogleTest tests find them even where CTest's per-test
# environment does not reach (the environment variables still override them).
target_compile_definitions(h3d_test_support PRIVATE
  H3D_DEFAULT_REFERENCE_DIR="${H3D_REFERENCE_DIR}" H3D_DEFAULT_BIN="$<TARGET_FILE:h3d>"
  H3D_DEFAULT_TEST_TMP="${CMAKE_CURRENT_BINARY_DIR}/tmp")

# One GoogleTest binary per folder and module; every *.cpp in it is part of the binary.
function(h3d_gtest name dir)
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*.cpp)
  if(NOT srcs)
    return()
  endif()
  add_executable(${name} ${srcs})
  target_link_libraries(${name} PRIVATE ${ARGN} h3d_test_support GTest::gtest_main h3d_warnings)
  add_dependencies(${name} h3d)
  gtest_discover_tests(${name} DISCOVERY_MODE PRE_TEST PROPERTIES ENVIRONMENT "${H3D_TEST_ENV}")
endfunction()

# Python-driven tests: each tests/<dir>/test_*.py is one CTest test run by Debian's python3.
function(h3d_pytests dir)
  file(GLOB scripts CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/test_*.py)
  foreach(s ${scripts})
    get_filename_component(n ${s} NAME_WE)
    # Tests of the mapper's commands exist only where the mapper is built (not in the core-only build).
    file(STRINGS ${s} needs_mapper REGEX "^# h3d-test: needs mapper")
    if(needs_mapper AND NOT TARGET h3d_mapper)
      continue()
    endif()
    add_test(NAME ${dir}.${n} COMMAND ${H3D_PYTHON} ${s})
    set_tests_properties(${dir}.${n} PROPERTIES ENVIRONMENT "${H3D_TEST_ENV};H3D_TOOLS_DIR=$<TARGET_FILE_DIR:h3d_npy_tool>"
                                               SKIP_RETURN_CODE 77 TIMEOUT 900)
  endforeach()
endfunction()

# A small tool for interop tests: reads any .npy with h3d's reader and writes it back in a chosen type.
add_executable(h3d_npy_tool support/npy_tool.cpp)
target_link_libraries(h3d_npy_tool PRIVATE h3d::formats h3d_warnings)

h3d_gtest(h3d_formats_tests unit/formats h3d::formats)
# plugin_test.cpp's modules: tests/support/test_module.cpp built several ways (not installed).
set(H3D_TEST_MODULE_DIR ${CMAKE_CURRENT_BINARY_DIR}/modules)
function(h3d_test_module file name stamp)
  set(t h3d_test_module_${file})
  add_library(${t} MODULE support/test_module.cpp)
  set_target_properties(${t} PROPERTIES OUTPUT_NAME h3d_${file} PREFIX lib
    LIBRARY_OUTPUT_DIRECTORY ${H3D_TEST_MODULE_DIR} CXX_VISIBILITY_PRESET hidden)
  target_include_directories(${t} PRIVATE ${H3D_ROOT})
  target_compile_definitions(${t} PRIVATE H3D_TEST_MODULE_NAME="${name}"
                                          H3D_TEST_MODULE_STAMP="${stamp}" ${ARGN})
  add_dependencies(h3d_formats_tests ${t})
endfunction()
h3d_test_module(test_good test_good test-stamp-1)
h3d_test_module(test_good2 test_good2 test-stamp-1)
h3d_test_module(test_stale test_stale old-stamp)
h3d_test_module(test_renamed test_other test-stamp-1)
h3d_test_module(test_noentry test_noentry test-stamp-1 H3D_TEST_MODULE_NO_ENTRY)
find_package(ZLIB REQUIRED)
target_link_libraries(h3d_formats_tests PRIVATE ZLIB::ZLIB ${CMAKE_DL_LIBS})
target_compile_definitions(h3d_formats_tests PRIVATE H3D_TEST_MODULE_DIR="${H3D_TEST_MODULE_DIR}"
                                                     H3D_BUILD_MODULE_DIR="${H3D_MODULE_DIR}")
h3d_gtest(h3d_converters_tests unit/converters h3d::converters)
h3d_gtest(h3d_conformance_tests conformance h3d::converters)
h3d_gtest(h3d_nn_tests unit/nn h3d::nn)
h3d_gtest(h3d_diffusion_tests unit/diffusion h3d::diffusion)
if(TARGET h3d_mapper)
  h3d_gtest(h3d_mapper_tests unit/mapper h3d::mapper)
  h3d_gtest(h3d_validate_tests unit/validate h3d::validate)
  h3d_gtest(h3d_sim_tests unit/sim h3d::sim)
  # onnx_test.cpp runs policy.onnx in OpenCV's dnn module.
  find_package(OpenCV REQUIRED COMPONENTS core dnn)
  find_package(Protobuf REQUIRED)
  find_package(ONNX REQUIRED)
  target_link_libraries(h3d_sim_tests PRIVATE opencv_core opencv_dnn onnx onnx_proto)
  target_include_directories(h3d_sim_tests SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()
h3d_gtest(h3d_robustness_tests robustness h3d::converters)
h3d_pytests(interop)
h3d_pytests(e2e)

# The Python module's tests (tests/python), with the build's module on PYTHONPATH. In a sanitizer
# build the interpreter (not instrumented) preloads the sanitizers' runtimes; leaks are not checked
# (the interpreter's own allocations outlive it by design).
if(TARGET h3dkit)
  set(H3D_PY_ENV "${H3D_TEST_ENV};PYTHONPATH=${CMAKE_BINARY_DIR}/python")
  if(H3D_SANITIZE)
    set(preload "")
    foreach(rt asan ubsan)
      if(H3D_SANITIZE MATCHES "address" AND rt STREQUAL "asan" OR H3D_SANITIZE MATCHES "undefined" AND rt STREQUAL "ubsan")
        execute_process(COMMAND ${CMAKE_CXX_COMPILER} -print-file-name=lib${rt}.so
                        OUTPUT_VARIABLE lib OUTPUT_STRIP_TRAILING_WHITESPACE)
        list(APPEND preload ${lib})
      endif()
    endforeach()
    string(REPLACE ";" ":" preload "${preload}")
    list(APPEND H3D_PY_ENV "LD_PRELOAD=${preload}" "ASAN_OPTIONS=detect_leaks=0:abort_on_error=1")
  endif()
  file(GLOB scripts CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/test_*.py)
  foreach(s ${scripts})
    get_filename_component(n ${s} NAME_WE)
    add_test(NAME python.${n} COMMAND ${H3D_PYTHON} ${s})
    set_tests_properties(python.${n} PROPERTIES ENVIRONMENT "${H3D_PY_ENV}" TIMEOUT 900
                                                SKIP_RETURN_CODE 77)
  endforeach()
endif()

add_test(NAME layering COMMAND ${CMAKE_COMMAND} -DROOT=${H3D_ROOT} -P ${CMAKE_CURRENT_SOURCE_DIR}/check_layering.cmake)

if(H3D_BUILD_BENCH AND NOT H3D_SANITIZE)
  add_subdirectory(bench)
endif()
