# h3d::sim: the MuJoCo side of the whole-body tracking policy (pipeline.md section 4): the MJCF
# generated from the robot model, RAII owners of MuJoCo's model and data, the vectorised
# environment and a speed probe. Static and position-independent: it is linked into a dlopen'ed
# module later, so that h3d's start-up never loads libmujoco. mujoco.h stays out of the public
# headers except sim/mujoco.hpp.
find_package(mujoco REQUIRED)
file(GLOB H3D_SIM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(h3d_sim STATIC ${H3D_SIM_SOURCES})
add_library(h3d::sim ALIAS h3d_sim)
set_target_properties(h3d_sim PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(h3d_sim PUBLIC ${H3D_ROOT})
target_link_libraries(h3d_sim
  PUBLIC h3d::mapper h3d::formats Threads::Threads
  PRIVATE h3d_warnings mujoco::mujoco)
