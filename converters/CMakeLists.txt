# h3d::converters: HumanML3D features <-> 22 joints, mirror, denormalise, smoothing, synthetic motions,
# and the batch conversion job.
add_library(h3d_converters
  src/skeleton.cpp
  src/features.cpp
  src/motion_ops.cpp
  src/plausibility.cpp
  src/synth.cpp
  src/convert_job.cpp
)
add_library(h3d::converters ALIAS h3d_converters)
target_include_directories(h3d_converters PUBLIC ${H3D_ROOT})
target_link_libraries(h3d_converters PUBLIC h3d::formats PRIVATE h3d_warnings nlohmann_json::nlohmann_json)
target_compile_definitions(h3d_converters PRIVATE H3D_SOURCE_DATA_DIR="${H3D_DATA_DIR}")
