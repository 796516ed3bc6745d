# h3d::validate: metrics, mapping-quality reports (HTML + PNG + JSON), controller clips, plots (OpenCV,
# private). Every src/*.cpp is part of it.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
file(GLOB H3D_VALIDATE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(h3d_validate ${H3D_VALIDATE_SOURCES})
add_library(h3d::validate ALIAS h3d_validate)
target_include_directories(h3d_validate PUBLIC ${H3D_ROOT})
target_include_directories(h3d_validate SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(h3d_validate PUBLIC h3d::mapper PRIVATE h3d_warnings nlohmann_json::nlohmann_json
                                                              ${OpenCV_LIBS})
