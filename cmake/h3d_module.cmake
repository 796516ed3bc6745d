# Modules loaded on first use (formats/plugin.hpp): MODULE libraries libh3d_NAME.so in
# ${H3D_MODULE_DIR}, which is <build>/lib/h3dkit so that ../lib/h3dkit beside <build>/cli/h3d finds
# them as in the install layout.
set(H3D_MODULE_DIR ${CMAKE_BINARY_DIR}/lib/h3dkit)

# h3d_module_stamp(NAME HEADER...): an INTERFACE target h3d_stamp_NAME whose users get
# "h3d/stamp_NAME.hpp" defining H3D_STAMP_NAME, a SHA-256 of the headers, regenerated at build time
# whenever one changes. The program and the module both compile it in; a module whose stamp differs
# was built against other headers and is refused.
function(h3d_module_stamp name)
  set(out ${CMAKE_BINARY_DIR}/stamps/h3d/stamp_${name}.hpp)
  string(REPLACE ";" "|" files "${ARGN}")
  add_custom_command(OUTPUT ${out}
    COMMAND ${CMAKE_COMMAND} -DNAME=${name} -DOUT=${out} -DROOT=${H3D_ROOT} -DFILES=${files}
            -P ${H3D_ROOT}/cmake/module_stamp.cmake
    DEPENDS ${ARGN} ${H3D_ROOT}/cmake/module_stamp.cmake VERBATIM)
  add_custom_target(h3d_stamp_${name}_header DEPENDS ${out})
  add_library(h3d_stamp_${name} INTERFACE)
  target_include_directories(h3d_stamp_${name} INTERFACE ${CMAKE_BINARY_DIR}/stamps)
  add_dependencies(h3d_stamp_${name} h3d_stamp_${name}_header)
endfunction()

# h3d_add_module(NAME SOURCES src... LIBS lib...): libh3d_NAME.so, hidden visibility, only the
# entry symbol exported (cmake/module.map), installed into lib/h3dkit.
function(h3d_add_module name)
  cmake_parse_arguments(M "" "" "SOURCES;LIBS" ${ARGN})
  set(t h3d_module_${name})
  add_library(${t} MODULE ${M_SOURCES})
  set_target_properties(${t} PROPERTIES OUTPUT_NAME h3d_${name} PREFIX lib
    LIBRARY_OUTPUT_DIRECTORY ${H3D_MODULE_DIR} CXX_VISIBILITY_PRESET hidden
    VISIBILITY_INLINES_HIDDEN ON LINK_DEPENDS ${H3D_ROOT}/cmake/module.map)
  target_include_directories(${t} PRIVATE ${H3D_ROOT})
  target_link_libraries(${t} PRIVATE h3d_stamp_${name} h3d_warnings ${M_LIBS})
  target_link_options(${t} PRIVATE -Wl,--version-script=${H3D_ROOT}/cmake/module.map
                      -Wl,--as-needed -Wl,--exclude-libs,ALL)
  install(TARGETS ${t} LIBRARY DESTINATION lib/h3dkit)
endfunction()
