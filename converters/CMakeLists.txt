# h3d::converters: HumanML3D features <-> 22 joints, mirror, denormalise, smoothing, synthetic motions,
# motion-capture import/export, and the batch conversion job. Every src/*.cpp but assimp_module.cpp
# is part of it; that one is the module libh3d_assimp.so (assimp, loaded when a scene file is read).
find_package(assimp REQUIRED)
file(GLOB H3D_CONVERTERS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
list(REMOVE_ITEM H3D_CONVERTERS_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/src/assimp_module.cpp)
h3d_module_stamp(assimp ${H3D_ROOT}/formats/plugin.hpp ${H3D_ROOT}/formats/error.hpp
                 ${CMAKE_CURRENT_SOURCE_DIR}/mocap.hpp ${CMAKE_CURRENT_SOURCE_DIR}/scene_import.hpp
                 ${CMAKE_CURRENT_SOURCE_DIR}/src/assimp_api.hpp)
add_library(h3d_converters ${H3D_CONVERTERS_SOURCES})
add_library(h3d::converters ALIAS h3d_converters)
target_include_directories(h3d_converters PUBLIC ${H3D_ROOT})
# The conversions give the reference's bits: no multiply and add contracted into one rounding, also
# in the functions compiled for processors with FMA (the AVX-512 decode).
target_compile_options(h3d_converters PRIVATE -ffp-contract=off)
target_link_libraries(h3d_converters PUBLIC h3d::formats PRIVATE h3d_warnings nlohmann_json::nlohmann_json
                                                                 h3d_stamp_assimp)
h3d_add_module(assimp SOURCES src/assimp_module.cpp LIBS assimp::assimp)
