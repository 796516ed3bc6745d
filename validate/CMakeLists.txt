# h3d::validate: metrics, mapping-quality reports (HTML + PNG + JSON), controller clips, plots. The
# drawing is OpenCV's core and imgproc in the module libh3d_draw_opencv.so (src/canvas.hpp), loaded
# when a figure is drawn; the library links no OpenCV. Every src/*.cpp but draw_opencv_module.cpp is
# part of it.
find_package(OpenCV REQUIRED COMPONENTS core imgproc)
file(GLOB H3D_VALIDATE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
list(REMOVE_ITEM H3D_VALIDATE_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/src/draw_opencv_module.cpp)
h3d_module_stamp(draw_opencv ${H3D_ROOT}/formats/plugin.hpp ${CMAKE_CURRENT_SOURCE_DIR}/src/canvas.hpp)
add_library(h3d_validate ${H3D_VALIDATE_SOURCES})
add_library(h3d::validate ALIAS h3d_validate)
target_include_directories(h3d_validate PUBLIC ${H3D_ROOT})
target_link_libraries(h3d_validate PUBLIC h3d::mapper PRIVATE h3d_warnings nlohmann_json::nlohmann_json
                                                              h3d_stamp_draw_opencv)
h3d_add_module(draw_opencv SOURCES src/draw_opencv_module.cpp LIBS opencv_core opencv_imgproc)
target_include_directories(h3d_module_draw_opencv SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
