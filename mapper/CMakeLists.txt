# h3d::mapper: robot model (URDF via urdfdom, meshes through converters' assimp module), kinematics
# templated on the scalar, limb specification, NPR objective, IK baselines (NLopt, Ceres), the angle
# signal network. Every src/*.cpp but ik_ceres.cpp is part of the library; ik_ceres.cpp is the module
# libh3d_ceres.so (Ceres, loaded by --method ceres and --autodiff). NLopt stays private.
find_package(urdfdom REQUIRED)
find_package(Ceres REQUIRED)
find_package(NLopt REQUIRED)
file(GLOB H3D_MAPPER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
list(REMOVE_ITEM H3D_MAPPER_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/src/ik_ceres.cpp)
# The Ceres module uses the program's mapper types: its stamp covers every header they come from.
file(GLOB H3D_CERES_STAMP_HEADERS CONFIGURE_DEPENDS ${H3D_ROOT}/formats/*.hpp ${H3D_ROOT}/nn/*.hpp
     ${H3D_ROOT}/converters/*.hpp ${CMAKE_CURRENT_SOURCE_DIR}/*.hpp ${CMAKE_CURRENT_SOURCE_DIR}/src/*.hpp)
h3d_module_stamp(ceres ${H3D_CERES_STAMP_HEADERS})
add_library(h3d_mapper ${H3D_MAPPER_SOURCES})
add_library(h3d::mapper ALIAS h3d_mapper)
# The collision search's AVX-512 path repeats the scalar arithmetic operation for operation (the
# same distances to the bit): no fused multiply-adds there.
set_source_files_properties(src/collision.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
target_include_directories(h3d_mapper PUBLIC ${H3D_ROOT})
target_include_directories(h3d_mapper SYSTEM PRIVATE ${urdfdom_INCLUDE_DIRS})
target_link_libraries(h3d_mapper
  PUBLIC h3d::converters h3d::nn Eigen3::Eigen
  PRIVATE h3d_warnings nlohmann_json::nlohmann_json ${urdfdom_LIBRARIES} NLopt::nlopt h3d_stamp_ceres)
# Programs that link the mapper export its symbols for the Ceres module.
target_link_options(h3d_mapper INTERFACE
  $<$<STREQUAL:$<TARGET_PROPERTY:TYPE>,EXECUTABLE>:-Wl,--dynamic-list=${H3D_ROOT}/cmake/host_exports.list>)
set_property(TARGET h3d_mapper APPEND PROPERTY INTERFACE_LINK_DEPENDS ${H3D_ROOT}/cmake/host_exports.list)
h3d_add_module(ceres SOURCES src/ik_ceres.cpp LIBS Ceres::ceres Eigen3::Eigen)
