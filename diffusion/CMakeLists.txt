# h3d::diffusion: text to motion (pipeline.md sections 1 and 5): noise schedules, probability-flow
# ODE and consistency samplers, classifier-free guidance. It may use formats, nn and converters.
file(GLOB H3D_DIFFUSION_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(h3d_diffusion ${H3D_DIFFUSION_SOURCES})
add_library(h3d::diffusion ALIAS h3d_diffusion)
set_target_properties(h3d_diffusion PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(h3d_diffusion PUBLIC ${H3D_ROOT})
target_link_libraries(h3d_diffusion PUBLIC h3d::nn h3d::converters h3d::formats Eigen3::Eigen
                                    PRIVATE h3d_warnings)
