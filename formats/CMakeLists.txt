# h3d::formats: .npy/.npz I/O, the HumanML3D corpus layout, safe file output, batch plumbing, PNG
# writing, and the loader of the modules (plugin.hpp).
add_library(h3d_formats
  src/npy.cpp
  src/corpus.cpp
  src/files.cpp
  src/batch.cpp
  src/npz.cpp
  src/png.cpp
  src/plugin.cpp
  src/pickle.cpp
)
add_library(h3d::formats ALIAS h3d_formats)
target_include_directories(h3d_formats PUBLIC ${H3D_ROOT})
find_package(ZLIB REQUIRED)
target_link_libraries(h3d_formats PUBLIC Threads::Threads ${CMAKE_DL_LIBS}
                                  PRIVATE h3d_warnings nlohmann_json::nlohmann_json ZLIB::ZLIB)
target_compile_definitions(h3d_formats PRIVATE H3D_BUILD_MODULE_DIR="${H3D_MODULE_DIR}")
target_compile_definitions(h3d_formats PRIVATE H3D_SOURCE_DATA_DIR="${H3D_DATA_DIR}")
