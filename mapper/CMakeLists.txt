# h3d::mapper: robot model (URDF via urdfdom, meshes via assimp), kinematics templated on the scalar,
# limb specification, NPR objective, IK baselines (NLopt, Ceres), the angle signal network.
# Every src/*.cpp is part of the library; Ceres and NLopt stay private to it.
find_package(urdfdom REQUIRED)
find_package(assimp REQUIRED)
find_package(Ceres REQUIRED)
find_package(NLopt REQUIRED)
file(GLOB H3D_MAPPER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(h3d_mapper ${H3D_MAPPER_SOURCES})
add_library(h3d::mapper ALIAS h3d_mapper)
target_include_directories(h3d_mapper PUBLIC ${H3D_ROOT})
target_include_directories(h3d_mapper SYSTEM PRIVATE ${urdfdom_INCLUDE_DIRS})
target_link_libraries(h3d_mapper
  PUBLIC h3d::converters Eigen3::Eigen
  PRIVATE h3d_warnings nlohmann_json::nlohmann_json ${urdfdom_LIBRARIES} assimp::assimp Ceres::ceres
          NLopt::nlopt)
target_compile_definitions(h3d_mapper PRIVATE H3D_SOURCE_DATA_DIR="${H3D_DATA_DIR}")
