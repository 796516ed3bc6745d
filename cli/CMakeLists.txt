# The h3d program: a thin layer of subcommands over the libraries.
set(H3D_CLI_SOURCES main.cpp cmd_convert.cpp cmd_corpus.cpp cmd_synth.cpp)
add_executable(h3d ${H3D_CLI_SOURCES})
target_link_libraries(h3d PRIVATE h3d::converters h3d::formats CLI11::CLI11 h3d_warnings)
