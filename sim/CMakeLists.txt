# h3d::sim: the simulator stage of pipeline.md section 4: the MJCF generated from the robot model,
# RAII owners of MuJoCo's model and data, the vectorised environment, PPO training on nn's PPO, the
# ONNX export, clip playback and a speed probe. mujoco.h stays out of the public headers except
# sim/mujoco.hpp.
#
# Two products from one set of position-independent objects:
#   h3d_sim          static library (tests link it with everything it needs);
#   libh3d_sim.so    the module `h3d sim` loads on first use (formats/plugin.hpp), so that no other
#                    command loads MuJoCo, ONNX or Open MPI at start-up. It contains the sim objects
#                    and nn's (PPO is not in the program); the h3d:: symbols of formats, converters,
#                    mapper and validate come from the program, which exports them
#                    (cmake/host_exports.list), as for libh3d_ceres.so.
find_package(mujoco REQUIRED)
find_package(Protobuf REQUIRED)
find_package(ONNX REQUIRED)
find_package(MPI COMPONENTS CXX)
find_package(OpenCV REQUIRED COMPONENTS core dnn)  # h3d sim eval --policy FILE.onnx
file(GLOB H3D_SIM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
list(APPEND H3D_SIM_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/src/onnx/onnx_export.cpp
     ${CMAKE_CURRENT_SOURCE_DIR}/src/onnx/onnx_policy.cpp)

add_library(h3d_sim_objects OBJECT ${H3D_SIM_SOURCES})
set_target_properties(h3d_sim_objects PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(h3d_sim_objects PUBLIC ${H3D_ROOT})
# Usage requirements only (an object library links nothing).
target_include_directories(h3d_sim_objects SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(h3d_sim_objects PRIVATE h3d_warnings mujoco::mujoco onnx onnx_proto
                      nlohmann_json::nlohmann_json h3d::validate h3d::mapper h3d::nn h3d::formats
                      Eigen3::Eigen)

add_library(h3d_sim STATIC $<TARGET_OBJECTS:h3d_sim_objects>)
add_library(h3d::sim ALIAS h3d_sim)
target_include_directories(h3d_sim PUBLIC ${H3D_ROOT})
target_link_libraries(h3d_sim
  PUBLIC h3d::validate h3d::mapper h3d::nn h3d::formats Threads::Threads
  PRIVATE mujoco::mujoco onnx onnx_proto opencv_core opencv_dnn)

# The module's interface stamp: every header whose types cross between the program and it.
file(GLOB H3D_SIM_STAMP_HEADERS CONFIGURE_DEPENDS ${H3D_ROOT}/formats/*.hpp ${H3D_ROOT}/nn/*.hpp
     ${H3D_ROOT}/converters/*.hpp ${H3D_ROOT}/mapper/*.hpp ${H3D_ROOT}/validate/*.hpp
     ${CMAKE_CURRENT_SOURCE_DIR}/*.hpp)
h3d_module_stamp(sim ${H3D_SIM_STAMP_HEADERS})
set(H3D_SIM_MODULE_LIBS mujoco::mujoco onnx onnx_proto opencv_core opencv_dnn Threads::Threads
    nlohmann_json::nlohmann_json
    Eigen3::Eigen $<TARGET_FILE:h3d_nn>)
if(MPI_CXX_FOUND)
  list(APPEND H3D_SIM_MODULE_LIBS MPI::MPI_CXX)
endif()
h3d_add_module(sim SOURCES src/module/sim_module.cpp $<TARGET_OBJECTS:h3d_sim_objects>
               LIBS ${H3D_SIM_MODULE_LIBS})
add_dependencies(h3d_module_sim h3d_nn)
if(MPI_CXX_FOUND)
  target_compile_definitions(h3d_module_sim PRIVATE H3D_WITH_MPI=1)
  message(STATUS "h3d sim train: data-parallel on Open MPI (${MPI_CXX_LIBRARIES})")
else()
  message(STATUS "h3d sim train: MPI not found, one process only")
endif()
