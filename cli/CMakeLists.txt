# The h3d program: a thin layer of subcommands over the libraries. The core-only (sanitizer) build has
# the commands of the core modules only.
set(H3D_CLI_SOURCES main.cpp cmd_convert.cpp cmd_corpus.cpp cmd_synth.cpp cmd_bvh.cpp cmd_import.cpp)
set(H3D_CLI_LIBS h3d::converters h3d::formats)
if(TARGET h3d_mapper)
  list(APPEND H3D_CLI_SOURCES cmd_spec.cpp cmd_map.cpp cmd_export.cpp cmd_report.cpp cmd_net.cpp cmd_pipeline.cpp
       cmd_gen.cpp)
  list(APPEND H3D_CLI_LIBS h3d::mapper h3d::validate h3d::diffusion)
endif()
add_executable(h3d ${H3D_CLI_SOURCES})
target_link_libraries(h3d PRIVATE ${H3D_CLI_LIBS} CLI11::CLI11 nlohmann_json::nlohmann_json h3d_warnings)
if(TARGET h3d_mapper)
  target_compile_definitions(h3d PRIVATE H3D_WITH_MAPPER=1)
endif()
# h3d sim: the options here, the work in the module libh3d_sim.so (MuJoCo, ONNX, MPI).
if(TARGET h3d_module_sim)
  target_sources(h3d PRIVATE cmd_sim.cpp)
  target_compile_definitions(h3d PRIVATE H3D_WITH_SIM=1)
  target_link_libraries(h3d PRIVATE h3d_stamp_sim)
  # The module takes the h3d:: functions of these libraries from the program: all of their objects
  # are linked in, not only those the commands call (a function only the simulator uses would be
  # missing at load time otherwise).
  # (Options come before the objects and the libraries on the command line.)
  target_link_options(h3d PRIVATE -Wl,--whole-archive $<TARGET_FILE:h3d_formats>
    $<TARGET_FILE:h3d_converters> $<TARGET_FILE:h3d_mapper> $<TARGET_FILE:h3d_validate>
    -Wl,--no-whole-archive)
endif()
# Only the shared libraries the program calls are recorded as needed: the heavy ones are the
# modules' (formats/plugin.hpp), loaded on first use.
target_link_options(h3d PRIVATE -Wl,--as-needed)
# Building the program builds the modules it loads (a module left behind by its headers is refused
# at load time: `--target h3d` must not leave one stale).
foreach(m ceres draw_opencv assimp sim)
  if(TARGET h3d_module_${m})
    add_dependencies(h3d h3d_module_${m})
  endif()
endforeach()
install(TARGETS h3d RUNTIME DESTINATION bin)
# The bundled data (files::data_dir() finds PREFIX/share/h3dkit beside PREFIX/bin).
install(DIRECTORY ${H3D_DATA_DIR}/ DESTINATION share/h3dkit)
