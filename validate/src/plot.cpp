#include "validate/plot.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "formats/files.hpp"
#include "validate/src/canvas.hpp"

namespace h3d::validate {
namespace {

using draw::Canvas;
using draw::Point;
using draw::Rgb;

std::string tick_label(double v) {
  char b[32];
  if (v != 0 && (std::fabs(v) >= 1e4 || std::fabs(v) < 1e-2))
    std::snprintf(b, sizeof b, "%.1e", v);
  else
    std::snprintf(b, sizeof b, "%.3g", v);
  return b;
}

// "Nice" tick step for a range.
double nice_step(double range, int target) {
  const double raw = range / std::max(1, target);
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 2.5, 5.0, 10.0})
    if (m * p >= raw) return m * p;
  return 10 * p;
}

// a + (b - a) * t with cv::Point's rounding (to nearest, ties to even).
Point along(Point a, Point b, double t) {
  return {a.x + static_cast<int>(std::lrint((b.x - a.x) * t)),
          a.y + static_cast<int>(std::lrint((b.y - a.y) * t))};
}

std::unique_ptr<Canvas> render(const std::vector<Series>& series, const PlotOptions& opt) {
  const int W = std::max(200, opt.width), H = std::max(150, opt.height);
  std::unique_ptr<Canvas> canvas = draw::make_canvas(W, H, {255, 255, 255});
  Canvas& img = *canvas;
  const int left = 80, right = opt.legend ? 170 : 20, top = 40, bottom = 55;
  const int pw = W - left - right, ph = H - top - bottom;
  auto fy = [&](double y) { return opt.log_y ? std::log10(y) : y; };
  double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
  for (const Series& s : series)
    for (std::size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i]) || (opt.log_y && !(s.y[i] > 0)))
        continue;
      x0 = std::min(x0, s.x[i]), x1 = std::max(x1, s.x[i]);
      y0 = std::min(y0, fy(s.y[i])), y1 = std::max(y1, fy(s.y[i]));
    }
  for (const auto& b : opt.bands)
    for (double v : {b.first, b.second})
      if (std::isfinite(v) && (!opt.log_y || v > 0))
        y0 = std::min(y0, fy(v)), y1 = std::max(y1, fy(v));
  for (const RefLine& l : opt.hlines)
    if (std::isfinite(l.value) && (!opt.log_y || l.value > 0))
      y0 = std::min(y0, fy(l.value)), y1 = std::max(y1, fy(l.value));
  if (x0 > x1) x0 = 0, x1 = 1;
  if (y0 > y1) y0 = 0, y1 = 1;
  if (x1 - x0 < 1e-12) x0 -= 0.5, x1 += 0.5;
  if (y1 - y0 < 1e-12) y0 -= 0.5, y1 += 0.5;
  const double pad = 0.05 * (y1 - y0);
  y0 -= pad, y1 += pad;
  auto px = [&](double x) {
    return left + static_cast<int>(std::lround((x - x0) / (x1 - x0) * pw));
  };
  auto py = [&](double y) {
    return top + ph - static_cast<int>(std::lround((fy(y) - y0) / (y1 - y0) * ph));
  };
  auto pyv = [&](double v) {
    return top + ph - static_cast<int>(std::lround((v - y0) / (y1 - y0) * ph));
  };
  for (const auto& b : opt.bands) {
    const int a = std::clamp(py(b.first), top, top + ph),
              c = std::clamp(py(b.second), top, top + ph);
    img.rectangle({left, std::min(a, c)}, {left + pw, std::max(a, c)}, {235, 235, 235},
                  draw::kFilled);
  }
  const Rgb grid{220, 220, 220}, ink{40, 40, 40};
  // Axes, grid and ticks.
  const double sx = nice_step(x1 - x0, 8);
  for (double x = std::ceil(x0 / sx) * sx; x <= x1 + 1e-9 * sx; x += sx) {
    img.line({px(x), top}, {px(x), top + ph}, grid, 1, false);
    img.text(tick_label(std::fabs(x) < 1e-9 * sx ? 0.0 : x), {px(x) - 15, top + ph + 18}, 0.4, ink,
             1, true);
  }
  const double sy = nice_step(y1 - y0, 6);
  for (double v = std::ceil(y0 / sy) * sy; v <= y1 + 1e-9 * sy; v += sy) {
    img.line({left, pyv(v)}, {left + pw, pyv(v)}, grid, 1, false);
    const double vv = std::fabs(v) < 1e-9 * sy ? 0.0 : v;
    img.text(tick_label(opt.log_y ? std::pow(10.0, vv) : vv), {8, pyv(v) + 4}, 0.4, ink, 1, true);
  }
  img.rectangle({left, top}, {left + pw, top + ph}, ink, 1);
  // Reference lines.
  auto ref_line = [&](Point a, Point b, const RefLine& l) {
    const Rgb col{l.rgb[0], l.rgb[1], l.rgb[2]};
    if (!l.dashed) {
      img.line(a, b, col, 1, true);
      return;
    }
    const double len = std::hypot(b.x - a.x, b.y - a.y);
    for (double d = 0; d < len; d += 10) {
      const double e = std::min(len, d + 6);
      img.line(along(a, b, d / len), along(a, b, e / len), col, 1, true);
    }
  };
  for (const RefLine& l : opt.hlines)
    if (std::isfinite(l.value) && (!opt.log_y || l.value > 0))
      ref_line({left, py(l.value)}, {left + pw, py(l.value)}, l);
  for (const RefLine& l : opt.vlines)
    if (std::isfinite(l.value) && l.value >= x0 && l.value <= x1)
      ref_line({px(l.value), top}, {px(l.value), top + ph}, l);
  // Series.
  int legend_y = top + 10;
  for (const Series& s : series) {
    const Rgb col{s.rgb[0], s.rgb[1], s.rgb[2]};
    Point prev;
    bool have = false;
    for (std::size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      const bool ok = std::isfinite(s.x[i]) && std::isfinite(s.y[i]) && (!opt.log_y || s.y[i] > 0);
      if (!ok) {
        have = false;
        continue;
      }
      const Point p{px(s.x[i]), py(s.y[i])};
      if (have && (!s.dashed || i % 2 == 0)) img.line(prev, p, col, 2, true);
      if (s.x.size() == 1) img.circle(p, 3, col, draw::kFilled, false);
      prev = p;
      have = true;
    }
    if (!opt.legend) continue;
    img.line({left + pw + 12, legend_y}, {left + pw + 36, legend_y}, col, 2, true);
    img.text(s.name.substr(0, 22), {left + pw + 42, legend_y + 4}, 0.42, ink, 1, true);
    legend_y += 18;
  }
  img.text(opt.title, {left, 25}, 0.6, ink, 1, true);
  img.text(opt.x_label, {left + pw / 2 - 30, H - 12}, 0.45, ink, 1, true);
  img.text(opt.y_label + (opt.log_y ? " (log)" : ""), {8, top - 10}, 0.45, ink, 1, true);
  return canvas;
}

}  // namespace

std::string line_plot_png_bytes(const std::vector<Series>& series, const PlotOptions& opt) {
  return draw::to_png(*render(series, opt));
}

std::string grid_plot_png_bytes(const std::vector<Panel>& panels, int columns,
                                const std::string& title) {
  const std::size_t cols = static_cast<std::size_t>(std::max(1, columns));
  std::vector<std::unique_ptr<Canvas>> imgs;
  for (const Panel& p : panels) imgs.push_back(render(p.series, p.options));
  const int head = title.empty() ? 0 : 36;
  int W = 1, H = head;
  std::vector<int> row_h;
  for (std::size_t r = 0; r * cols < imgs.size(); ++r) {
    int w = 0, h = 0;
    for (std::size_t c = 0; c < cols && r * cols + c < imgs.size(); ++c)
      w += imgs[r * cols + c]->width(), h = std::max(h, imgs[r * cols + c]->height());
    W = std::max(W, w);
    H += h;
    row_h.push_back(h);
  }
  std::unique_ptr<Canvas> out = draw::make_canvas(W, std::max(H, 1), {255, 255, 255});
  if (head) out->text(title, {10, 25}, 0.7, {40, 40, 40}, 1, true);
  int y = head;
  for (std::size_t r = 0; r < row_h.size(); ++r) {
    int x = 0;
    for (std::size_t c = 0; c < cols && r * cols + c < imgs.size(); ++c) {
      const Canvas& m = *imgs[r * cols + c];
      out->paste(m, {x, y});
      x += m.width();
    }
    y += row_h[r];
  }
  return draw::to_png(*out);
}

void line_plot_png(const std::string& path, const std::vector<Series>& series,
                   const PlotOptions& opt) {
  files::write_atomic(path, line_plot_png_bytes(series, opt));
}

}  // namespace h3d::validate
