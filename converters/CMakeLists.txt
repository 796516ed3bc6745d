# h3d::converters: HumanML3D features <-> 22 joints, mirror, denormalise, smoothing, synthetic motions,
# motion-capture import/export (assimp), and the batch conversion job. Every src/*.cpp is part of it.
find_package(assimp REQUIRED)
file(GLOB H3D_CONVERTERS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(h3d_converters ${H3D_CONVERTERS_SOURCES})
add_library(h3d::converters ALIAS h3d_converters)
target_include_directories(h3d_converters PUBLIC ${H3D_ROOT})
target_link_libraries(h3d_converters PUBLIC h3d::formats PRIVATE h3d_warnings nlohmann_json::nlohmann_json
                                                                 assimp::assimp)
target_compile_definitions(h3d_converters PRIVATE H3D_SOURCE_DATA_DIR="${H3D_DATA_DIR}")
