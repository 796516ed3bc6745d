# h3dkit, the CPython module: the libraries on numpy arrays, a thin layer like the h3d program
# (h3dkit.pyi is its interface). Built into <build>/python; installed into PREFIX/lib/h3dkit/python
# beside the modules it loads (PREFIX/lib/h3dkit) and the data (PREFIX/share/h3dkit).
set(H3D_PY_SOURCES src/module.cpp src/clips.cpp src/convert.cpp)
set(H3D_PY_LIBS h3d::converters h3d::formats)
if(TARGET h3d_mapper)
  list(APPEND H3D_PY_SOURCES src/map.cpp)
  list(APPEND H3D_PY_LIBS h3d::mapper h3d::validate)
endif()
pybind11_add_module(h3dkit MODULE NO_EXTRAS ${H3D_PY_SOURCES})
target_include_directories(h3dkit PRIVATE ${H3D_ROOT})
target_link_libraries(h3dkit PRIVATE ${H3D_PY_LIBS} h3d_warnings ${CMAKE_DL_LIBS})
target_compile_definitions(h3dkit PRIVATE H3D_VERSION="${PROJECT_VERSION}")
if(TARGET h3d_mapper)
  target_compile_definitions(h3dkit PRIVATE H3D_PY_WITH_MAPPER=1)
  # method="ceres" loads libh3d_ceres.so, which takes the mapper's functions from its host.
  if(TARGET h3d_module_ceres)
    add_dependencies(h3dkit h3d_module_ceres)
  endif()
endif()
# pybind11 hides its own symbols; the libraries' h3d:: functions stay visible for the modules.
set_target_properties(h3dkit PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python)
configure_file(h3dkit.pyi ${CMAKE_BINARY_DIR}/python/h3dkit.pyi COPYONLY)
install(TARGETS h3dkit LIBRARY DESTINATION lib/h3dkit/python)
install(FILES h3dkit.pyi DESTINATION lib/h3dkit/python)
