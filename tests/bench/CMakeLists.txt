# Google Benchmark binaries (not tests): run by scripts/bench.sh, figures in the README.
find_package(benchmark REQUIRED)
file(GLOB bench_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(s ${bench_srcs})
  get_filename_component(n ${s} NAME_WE)
  add_executable(h3d_${n} ${s})
  target_link_libraries(h3d_${n} PRIVATE h3d::converters benchmark::benchmark h3d_warnings)
endforeach()
