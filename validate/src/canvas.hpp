#pragma once
// Internal: the drawing operations of the figures (plot.cpp, figures.cpp) on an RGB image. The
// implementation is OpenCV's core and imgproc in the module libh3d_draw_opencv.so
// (draw_opencv_module.cpp), loaded when the first canvas is made, so that commands which draw
// nothing do not load OpenCV.

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace h3d::validate::draw {

struct Point {
  Point() = default;
  Point(int x_, int y_) : x(x_), y(y_) {}
  int x = 0, y = 0;
};

struct Rgb {
  std::uint8_t r = 0, g = 0, b = 0;
};

constexpr int kFilled = -1;  // thickness of filled shapes

enum class Interp { kNearest, kArea };

// The operations map one to one onto OpenCV calls: line (cv::line), circle, rectangle (two
// corners, both inside), text (cv::putText, FONT_HERSHEY_SIMPLEX), fill_convex
// (cv::fillConvexPoly); `smooth` = LINE_AA, else LINE_8.
class Canvas {
 public:
  virtual ~Canvas() = default;
  virtual int width() const = 0;
  virtual int height() const = 0;
  // Row y starts at rgb() + y * stride(); 3 bytes (R, G, B) per pixel.
  virtual const std::uint8_t* rgb() const = 0;
  virtual std::size_t stride() const = 0;

  virtual void line(Point a, Point b, Rgb c, int thickness, bool smooth) = 0;
  virtual void circle(Point centre, int radius, Rgb c, int thickness, bool smooth) = 0;
  virtual void rectangle(Point a, Point b, Rgb c, int thickness) = 0;
  virtual void text(const std::string& s, Point origin, double scale, Rgb c, int thickness,
                    bool smooth) = 0;
  virtual void fill_convex(const std::vector<Point>& pts, Rgb c, bool smooth) = 0;
  // Copies `src` with its top left corner at `at` (it must fit).
  virtual void paste(const Canvas& src, Point at) = 0;
  // this = w_over * over + w_self * this (cv::addWeighted), over of the same size.
  virtual void blend(const Canvas& over, double w_over, double w_self) = 0;
  virtual std::unique_ptr<Canvas> clone() const = 0;
  virtual std::unique_ptr<Canvas> resized(int width, int height, Interp how) const = 0;
};

// The module's function table (plugin::load_api).
struct Api {
  std::unique_ptr<Canvas> (*make)(int width, int height, Rgb fill);
  // An 8-bit grey image (rows of `width` bytes) through the viridis colour map.
  std::unique_ptr<Canvas> (*viridis)(const std::uint8_t* grey, int width, int height);
};

// Through the module, loaded on the first call. @throws h3d::Error when it cannot be loaded.
std::unique_ptr<Canvas> make_canvas(int width, int height, Rgb fill);
std::unique_ptr<Canvas> viridis(const std::uint8_t* grey, int width, int height);

// The canvas as PNG bytes (png::encode_rgb).
std::string to_png(const Canvas& c);

}  // namespace h3d::validate::draw
