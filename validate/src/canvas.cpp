#include "validate/src/canvas.hpp"

#include "formats/plugin.hpp"
#include "formats/png.hpp"
#include "h3d/stamp_draw_opencv.hpp"

namespace h3d::validate::draw {
namespace {
const Api& api() {
  return plugin::load_api<Api>("draw_opencv", H3D_STAMP_DRAW_OPENCV);
}
}  // namespace

std::unique_ptr<Canvas> make_canvas(int width, int height, Rgb fill) {
  return api().make(width, height, fill);
}

std::unique_ptr<Canvas> viridis(const std::uint8_t* grey, int width, int height) {
  return api().viridis(grey, width, height);
}

std::string to_png(const Canvas& c) {
  return png::encode_rgb(c.rgb(), c.width(), c.height(), c.stride());
}

}  // namespace h3d::validate::draw
