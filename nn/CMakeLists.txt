# h3d::nn: the one neural-network core (layers, losses, Adam, model tensors) of pipeline.md section 5,
# on the ground floor beside formats: the mapper's angle network, the simulator's policy and the
# diffusion generator are built from it. Eigen only.
file(GLOB H3D_NN_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(h3d_nn ${H3D_NN_SOURCES})
add_library(h3d::nn ALIAS h3d_nn)
set_target_properties(h3d_nn PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(h3d_nn PUBLIC ${H3D_ROOT})
target_link_libraries(h3d_nn PUBLIC h3d::formats Eigen3::Eigen PRIVATE h3d_warnings)
