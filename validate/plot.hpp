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

/// @brief A horizontal (PlotOptions::hlines) or vertical (vlines) reference line.
struct RefLine {
  double value = 0;
  std::array<unsigned char, 3> rgb{200, 30, 30};
  bool dashed = true;
};

struct PlotOptions {
  std::string title, x_label, y_label;
  int width = 900, height = 480;
  bool log_y = false;                            ///< logarithmic y axis (positive values only)
  std::vector<std::pair<double, double>> bands;  ///< shaded horizontal bands [y0, y1] (e.g. limits)
  std::vector<RefLine> hlines;  ///< reference lines at y values (e.g. limits), part of the y range
  std::vector<RefLine> vlines;  ///< reference lines at x values (e.g. a marked frame)
  bool legend = true;           ///< the legend column on the right (false: the plot is wider)
};

/// @brief Renders the series and writes a PNG atomically. @throws h3d::Error naming the file.
void line_plot_png(const std::string& path, const std::vector<Series>& series,
                   const PlotOptions& opt);

/// @brief The same, as PNG bytes.
std::string line_plot_png_bytes(const std::vector<Series>& series, const PlotOptions& opt);

/// @brief One panel of grid_plot_png_bytes().
struct Panel {
  std::vector<Series> series;
  PlotOptions options;  ///< width and height: the panel's size
};

/// @brief Several plots in one PNG, row by row, `columns` per row (each row as tall as its
/// tallest panel), under an optional title.
std::string grid_plot_png_bytes(const std::vector<Panel>& panels, int columns,
                                const std::string& title = "");

}  // namespace h3d::validate
