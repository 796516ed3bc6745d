# h3d::formats: .npy/.npz I/O, the HumanML3D corpus layout, safe file output, batch plumbing.
add_library(h3d_formats
  src/npy.cpp
  src/corpus.cpp
  src/files.cpp
  src/batch.cpp
  src/npz.cpp
)
add_library(h3d::formats ALIAS h3d_formats)
target_include_directories(h3d_formats PUBLIC ${H3D_ROOT})
find_package(ZLIB REQUIRED)
target_link_libraries(h3d_formats PUBLIC Threads::Threads PRIVATE h3d_warnings nlohmann_json::nlohmann_json ZLIB::ZLIB)
