#pragma once
/// @file
/// @brief Line plots written as PNG (OpenCV): training curves, error curves, joint angles against
/// their limits. Plain and deterministic: the same data give the same bytes.

#include <array>
#include <string>
#include <vector>

namespace h3d::validate {

struct Series {
  std::string name;
  std::vector<double> x, y;  ///< same length; non-finite y values are gaps
  std::array<unsigned char, 3> rgb{31, 119, 180};
  bool dashed = false;
};

struct PlotOptions {
  std::string title, x_label, y_label;
  int width = 900, height = 480;
  bool log_y = false;                            ///< logarithmic y axis (positive values only)
  std::vector<std::pair<double, double>> bands;  ///< shaded horizontal bands [y0, y1] (e.g. limits)
};

/// @brief Renders the series and writes a PNG atomically. @throws h3d::Error naming the file.
void line_plot_png(const std::string& path, const std::vector<Series>& series,
                   const PlotOptions& opt);

/// @brief The same, as PNG bytes.
std::string line_plot_png_bytes(const std::vector<Series>& series, const PlotOptions& opt);

}  // namespace h3d::validate
