// The module libh3d_draw_opencv.so: validate/src/canvas.hpp's Canvas on a cv::Mat holding R, G, B
// in that order (OpenCV's drawing treats the channels alike, so only the colour map needs a swap).

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "formats/plugin.hpp"
#include "h3d/stamp_draw_opencv.hpp"
#include "validate/src/canvas.hpp"

namespace h3d::validate::draw {
namespace {

cv::Scalar scalar(Rgb c) {
  return cv::Scalar(c.r, c.g, c.b);
}

cv::Point pt(Point p) {
  return {p.x, p.y};
}

int line_type(bool smooth) {
  return smooth ? cv::LINE_AA : cv::LINE_8;
}

class MatCanvas final : public Canvas {
 public:
  explicit MatCanvas(cv::Mat m) : m_(std::move(m)) {}
  int width() const override { return m_.cols; }
  int height() const override { return m_.rows; }
  const std::uint8_t* rgb() const override { return m_.data; }
  std::size_t stride() const override { return m_.step[0]; }

  void line(Point a, Point b, Rgb c, int thickness, bool smooth) override {
    cv::line(m_, pt(a), pt(b), scalar(c), thickness, line_type(smooth));
  }
  void circle(Point centre, int radius, Rgb c, int thickness, bool smooth) override {
    cv::circle(m_, pt(centre), radius, scalar(c), thickness, line_type(smooth));
  }
  void rectangle(Point a, Point b, Rgb c, int thickness) override {
    cv::rectangle(m_, pt(a), pt(b), scalar(c), thickness);
  }
  void text(const std::string& s, Point origin, double scale, Rgb c, int thickness,
            bool smooth) override {
    cv::putText(m_, s, pt(origin), cv::FONT_HERSHEY_SIMPLEX, scale, scalar(c), thickness,
                line_type(smooth));
  }
  void fill_convex(const std::vector<Point>& pts, Rgb c, bool smooth) override {
    std::vector<cv::Point> p;
    for (const Point& q : pts) p.push_back(pt(q));
    cv::fillConvexPoly(m_, p, scalar(c), line_type(smooth));
  }
  void paste(const Canvas& src, Point at) override {
    const cv::Mat& s = mat(src);
    s.copyTo(m_(cv::Rect(at.x, at.y, s.cols, s.rows)));
  }
  void blend(const Canvas& over, double w_over, double w_self) override {
    cv::addWeighted(mat(over), w_over, m_, w_self, 0, m_);
  }
  std::unique_ptr<Canvas> clone() const override { return std::make_unique<MatCanvas>(m_.clone()); }
  std::unique_ptr<Canvas> resized(int w, int h, Interp how) const override {
    cv::Mat out;
    cv::resize(m_, out, cv::Size(w, h), 0, 0,
               how == Interp::kArea ? cv::INTER_AREA : cv::INTER_NEAREST);
    return std::make_unique<MatCanvas>(std::move(out));
  }

 private:
  // Every Canvas is a MatCanvas: this module makes them all.
  static const cv::Mat& mat(const Canvas& c) { return static_cast<const MatCanvas&>(c).m_; }
  cv::Mat m_;
};

std::unique_ptr<Canvas> make(int width, int height, Rgb fill) {
  return std::make_unique<MatCanvas>(cv::Mat(height, width, CV_8UC3, scalar(fill)));
}

std::unique_ptr<Canvas> viridis(const std::uint8_t* grey, int width, int height) {
  const cv::Mat g(height, width, CV_8UC1, const_cast<std::uint8_t*>(grey));
  cv::Mat bgr, rgb;
  cv::applyColorMap(g, bgr, cv::COLORMAP_VIRIDIS);
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return std::make_unique<MatCanvas>(std::move(rgb));
}

const Api kApi{make, viridis};

}  // namespace
}  // namespace h3d::validate::draw

H3D_DEFINE_MODULE("draw_opencv", H3D_STAMP_DRAW_OPENCV, &h3d::validate::draw::kApi)
