// Reports: a clip's page, figures and metrics.json; the corpus page with failed clips, links and
// the sortable table; page names; the GIF encoder (decoded back here by an independent LZW
// decoder); the plot helpers.

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "converters/synth.hpp"
#include "formats/error.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"
#include "tests/support/test_support.hpp"
#include "validate/plot.hpp"
#include "validate/report.hpp"
#include "validate/report_figures.hpp"

using namespace h3d;
using namespace h3d::validate;
namespace fs = std::filesystem;

namespace {

std::string read(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

bool is_png(const std::string& b) {
  return b.size() > 8 && b.compare(0, 8, std::string("\x89PNG\r\n\x1a\n", 8)) == 0;
}

// A synthetic motion with angles from the robot's default pose plus a wave of the left arm.
ClipInput synth_clip(std::size_t motion, const std::string& name) {
  const auto motions = converters::load_motions(converters::default_motion_dir());
  ClipInput c;
  c.name = name;
  c.joints = converters::synthesize(motions.at(motion), c.frames);
  const auto& m = mapper::RobotModel::nao();
  for (std::size_t t = 0; t < c.frames; ++t)
    for (std::size_t i = 0; i < m.dof(); ++i) {
      double v = m.default_pose()[static_cast<Eigen::Index>(i)];
      if (i == 0) v = 1.5 - 1.2 * std::sin(0.1 * static_cast<double>(t));
      c.angles.push_back(v);
    }
  return c;
}

// Src attributes of <img> tags.
std::vector<std::string> images(const std::string& html) {
  std::vector<std::string> out;
  for (std::size_t p = html.find("<img src=\""); p != std::string::npos;
       p = html.find("<img src=\"", p + 1)) {
    const std::size_t a = p + 10, b = html.find('"', a);
    out.push_back(html.substr(a, b - a));
  }
  return out;
}

// --- An independent GIF reader (enough for encode_gif's output) -----------------------------

struct Gif {
  int w = 0, h = 0;
  std::vector<std::uint8_t> palette;
  std::vector<std::vector<std::uint8_t>> frames;  // palette indices
  std::vector<int> delays;
  bool loops = false;
};

std::vector<std::uint8_t> lzw_decode(const std::vector<std::uint8_t>& data, int min_size,
                                     std::size_t expect) {
  const int clear = 1 << min_size, end = clear + 1;
  std::vector<std::vector<std::uint8_t>> dict;
  auto reset = [&] {
    dict.clear();
    for (int i = 0; i < clear; ++i) dict.push_back({static_cast<std::uint8_t>(i)});
    dict.push_back({});
    dict.push_back({});
  };
  reset();
  int size = min_size + 1;
  std::size_t bitpos = 0;
  auto next = [&]() -> int {
    int v = 0;
    for (int i = 0; i < size; ++i, ++bitpos) {
      if (bitpos / 8 >= data.size()) return -1;
      v |= ((data[bitpos / 8] >> (bitpos % 8)) & 1) << i;
    }
    return v;
  };
  std::vector<std::uint8_t> out;
  int prev = -1;
  for (;;) {
    const int code = next();
    if (code < 0 || code == end) break;
    if (code == clear) {
      reset();
      size = min_size + 1;
      prev = -1;
      continue;
    }
    std::vector<std::uint8_t> entry;
    if (code < static_cast<int>(dict.size())) {
      entry = dict[static_cast<std::size_t>(code)];
      if (prev >= 0) {
        auto e = dict[static_cast<std::size_t>(prev)];
        e.push_back(entry[0]);
        dict.push_back(e);
      }
    } else {
      EXPECT_EQ(code, static_cast<int>(dict.size()));
      EXPECT_GE(prev, 0);
      if (prev < 0) break;
      entry = dict[static_cast<std::size_t>(prev)];
      entry.push_back(entry[0]);
      dict.push_back(entry);
    }
    out.insert(out.end(), entry.begin(), entry.end());
    prev = code;
    if (static_cast<int>(dict.size()) == (1 << size) && size < 12) ++size;
  }
  EXPECT_EQ(out.size(), expect);
  return out;
}

Gif read_gif(const std::string& s) {
  Gif g;
  auto u8 = [&](std::size_t i) { return static_cast<std::uint8_t>(s.at(i)); };
  auto u16 = [&](std::size_t i) { return u8(i) | (u8(i + 1) << 8); };
  EXPECT_EQ(s.substr(0, 6), "GIF89a");
  g.w = u16(6), g.h = u16(8);
  const std::uint8_t flags = u8(10);
  EXPECT_TRUE(flags & 0x80);
  const std::size_t ncol = 2u << (flags & 7);
  std::size_t p = 13;
  for (std::size_t i = 0; i < 3 * ncol; ++i) g.palette.push_back(u8(p + i));
  p += 3 * ncol;
  for (;;) {
    const std::uint8_t b = u8(p++);
    if (b == 0x3B) break;
    if (b == 0x21) {
      const std::uint8_t label = u8(p++);
      std::string payload;
      for (std::uint8_t n = u8(p++); n; n = u8(p++)) payload += s.substr(p, n), p += n;
      if (label == 0xF9)
        g.delays.push_back(static_cast<std::uint8_t>(payload[1]) |
                           (static_cast<std::uint8_t>(payload[2]) << 8));
      if (label == 0xFF && payload.rfind("NETSCAPE2.0", 0) == 0) g.loops = true;
      continue;
    }
    EXPECT_EQ(b, 0x2C);
    const int w = u16(p + 4), h = u16(p + 6);
    EXPECT_EQ(w, g.w);
    EXPECT_EQ(h, g.h);
    p += 9;
    const int min_size = u8(p++);
    std::vector<std::uint8_t> data;
    for (std::uint8_t n = u8(p++); n; n = u8(p++))
      data.insert(data.end(), s.begin() + static_cast<long>(p),
                  s.begin() + static_cast<long>(p + n)),
          p += n;
    g.frames.push_back(
        lzw_decode(data, min_size, static_cast<std::size_t>(w) * static_cast<std::size_t>(h)));
  }
  return g;
}

}  // namespace

TEST(Report, ClipPageFiguresAndJson) {
  const std::string dir = test::scratch_dir();
  const ClipInput c = synth_clip(0, "walk/one");
  ReportOptions ro;
  ro.stick_frames = {0, 5, 100000};  // out of range frames are dropped
  const ClipEntry e = report_clip(dir, c, {}, ro);
  ASSERT_TRUE(e.ok) << e.error;
  EXPECT_EQ(e.page, "clips/walk_one/index.html");
  const fs::path page = fs::path(dir) / e.page;
  ASSERT_TRUE(fs::exists(page));
  const std::string html = read(page);
  EXPECT_EQ(html.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_NE(html.find("<table id=\"summary\">"), std::string::npos);
  EXPECT_NE(html.find("<table id=\"joints\""), std::string::npos);
  EXPECT_NE(html.find("LShoulderPitch"), std::string::npos);
  EXPECT_NE(html.find("../../index.html"), std::string::npos);
  EXPECT_EQ(html.find("http"), std::string::npos);  // no external resources
  const auto imgs = images(html);
  EXPECT_EQ(imgs.size(), 6u);
  for (const auto& src : imgs) {
    const std::string b = read(page.parent_path() / src);
    EXPECT_TRUE(is_png(b)) << src;
  }
  const auto j = nlohmann::json::parse(read(page.parent_path() / "metrics.json"));
  EXPECT_EQ(j["summary"]["name"], "walk/one");
  EXPECT_EQ(j["per_frame"]["npr_total"].size(), c.frames);
  EXPECT_DOUBLE_EQ(j["summary"]["npr"]["total"].get<double>(), e.summary.npr.total);
  // No temporary files left.
  for (const auto& f : fs::recursive_directory_iterator(dir))
    EXPECT_NE(f.path().filename().string()[0], '.') << f.path();
}

TEST(Report, FiguresAreDeterministicPngs) {
  const ClipInput c = synth_clip(1, "c");
  const ClipMetrics m = compute_clip_metrics(c);
  for (const std::string& b :
       {npr_heatmap_png(m), trajectories_png(m), joint_angles_png(m), joint_velocities_png(m),
        timeline_png(m), stick_figures_png(c, m, mapper::RobotModel::nao(), {0, 3})})
    EXPECT_TRUE(is_png(b));
  EXPECT_EQ(npr_heatmap_png(m), npr_heatmap_png(compute_clip_metrics(c)));
  EXPECT_THROW(stick_figures_png(c, m, mapper::RobotModel::nao(), {c.frames}), Error);
  // Without human joints: the robot only (spec given).
  ClipInput s = c;
  s.spec = mapper::limb_spec(c.joints, c.frames);
  s.joints.clear();
  const ClipMetrics ms = compute_clip_metrics(s);
  EXPECT_TRUE(
      is_png(stick_figures_png(s, ms, mapper::RobotModel::nao(), default_stick_frames(ms))));
  EXPECT_TRUE(is_png(timeline_png(ms)));
  const auto frames = default_stick_frames(m);
  EXPECT_EQ(frames.front(), 0u);
  EXPECT_EQ(frames.back(), c.frames - 1);
}

TEST(Report, CorpusPageListsEveryClipWorstFirstWithFailures) {
  const std::string dir = test::scratch_dir();
  std::vector<ClipEntry> entries;
  entries.push_back(report_clip(dir, synth_clip(0, "a")));
  ClipInput b = synth_clip(1, "b");
  for (std::size_t i = 0; i < b.angles.size(); i += 3) b.angles[i] += 0.5;  // a worse mapping
  entries.push_back(report_clip(dir, b));
  ClipInput bad = synth_clip(2, "bad<clip>");
  bad.angles.resize(5);  // wrong size
  entries.push_back(report_clip(dir, bad));
  entries.push_back(failed_entry("missing", "missing.npy: no such file"));
  ASSERT_TRUE(entries[0].ok);
  ASSERT_TRUE(entries[1].ok);
  ASSERT_FALSE(entries[2].ok);
  EXPECT_NE(entries[2].error.find("joint angles"), std::string::npos);
  ReportOptions ro;
  ro.title = "test report";
  const CorpusMetrics c = write_corpus_report(dir, entries, ro);
  EXPECT_EQ(c.clips, 4u);
  EXPECT_EQ(c.failed, 2u);
  const std::string html = read(fs::path(dir) / "index.html");
  EXPECT_NE(html.find("<table id=\"clips\" class=\"sortable\">"), std::string::npos);
  EXPECT_NE(html.find("<script>"), std::string::npos);
  EXPECT_NE(html.find("missing.npy: no such file"), std::string::npos);
  EXPECT_NE(html.find("bad&lt;clip&gt;"), std::string::npos);  // escaped
  EXPECT_EQ(html.find("bad<clip>"), std::string::npos);
  EXPECT_EQ(html.find("http"), std::string::npos);
  // Every clip has a page and is linked; failed ones first, then the worse mapping.
  for (const ClipEntry& e : entries) {
    EXPECT_FALSE(e.page.empty());
    EXPECT_TRUE(fs::exists(fs::path(dir) / e.page)) << e.page;
    EXPECT_NE(html.find("href=\"" + e.page + "\""), std::string::npos) << e.page;
  }
  const std::size_t pa = html.find("clips/a/index.html"), pb = html.find("clips/b/index.html"),
                    pm = html.find("clips/missing/index.html");
  EXPECT_LT(pm, pb);
  EXPECT_LT(pb, pa);
  EXPECT_NE(read(fs::path(dir) / entries[3].page).find("missing.npy: no such file"),
            std::string::npos);
  EXPECT_TRUE(is_png(read(fs::path(dir) / "corpus_npr.png")));
  const auto j = nlohmann::json::parse(read(fs::path(dir) / "metrics.json"));
  EXPECT_EQ(j["clips"].size(), 4u);
  EXPECT_EQ(j["corpus"]["ok"], 2);
  EXPECT_EQ(j["clips"][2]["name"], "b");
  EXPECT_EQ(j["clips"][3]["name"], "a");
  EXPECT_DOUBLE_EQ(j["clips"][3]["npr"]["total"].get<double>(), entries[0].summary.npr.total);
  // Two entries on one page are refused.
  std::vector<ClipEntry> dup{failed_entry("x/y", "e"), failed_entry("x_y", "e")};
  EXPECT_THROW(write_corpus_report(dir, dup, ro), Error);
}

TEST(Report, WriteReportInOneCall) {
  const std::string dir = test::scratch_dir();
  const CorpusMetrics c = write_report(dir, {synth_clip(3, "s")}, {failed_entry("f", "f: bad")});
  EXPECT_EQ(c.ok, 1u);
  EXPECT_EQ(c.failed, 1u);
  EXPECT_TRUE(fs::exists(fs::path(dir) / "index.html"));
  EXPECT_TRUE(fs::exists(fs::path(dir) / "clips/s/index.html"));
  EXPECT_TRUE(fs::exists(fs::path(dir) / "clips/f/index.html"));
}

TEST(Report, PageNames) {
  EXPECT_EQ(clip_page_path("012314"), "clips/012314/index.html");
  EXPECT_EQ(clip_page_path("a/b c"), "clips/a_b_c/index.html");
  EXPECT_EQ(clip_page_path(".."), "clips/_./index.html");
  EXPECT_EQ(clip_page_path(""), "clips/clip/index.html");
  EXPECT_EQ(html_escape("<a href=\"x\">&'"), "&lt;a href=&quot;x&quot;&gt;&amp;&#39;");
}

TEST(Report, GifRoundTrip) {
  // Frames with every palette colour and runs long enough to fill the LZW table several times.
  std::vector<RgbImage> frames;
  const int W = 157, H = 93;
  for (int f = 0; f < 3; ++f) {
    RgbImage im;
    im.width = W, im.height = H;
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const int i = (x * 7 + y * 13 + f * 31 + (x * y) % 17) % 256;
        const auto& p = gif_palette();
        const int k = (y / 10 + x / 40) % 3 == 0 ? 255 : i;  // runs of one colour
        im.rgb.insert(im.rgb.end(), {p[3 * k], p[3 * k + 1], p[3 * k + 2]});
      }
    frames.push_back(im);
  }
  const std::string gif = encode_gif(frames, 7);
  const Gif g = read_gif(gif);
  EXPECT_EQ(g.w, W);
  EXPECT_EQ(g.h, H);
  EXPECT_TRUE(g.loops);
  ASSERT_EQ(g.frames.size(), 3u);
  EXPECT_EQ(g.delays, (std::vector<int>{7, 7, 7}));
  EXPECT_EQ(g.palette, gif_palette());
  for (std::size_t f = 0; f < 3; ++f)
    for (std::size_t i = 0; i < g.frames[f].size(); ++i) {
      const auto& rgb = frames[f].rgb;
      ASSERT_EQ(g.frames[f][i], gif_palette_index(rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]))
          << "frame " << f << " pixel " << i;
    }
  // Every palette colour maps onto itself.
  for (int k = 0; k < 256; ++k) {
    const auto& p = gif_palette();
    EXPECT_EQ(gif_palette_index(p[3 * k], p[3 * k + 1], p[3 * k + 2]), k);
  }
  EXPECT_THROW(encode_gif({}, 5), Error);
}

TEST(Report, AnimationOption) {
  const std::string dir = test::scratch_dir();
  ReportOptions ro;
  ro.animation = true;
  ro.animation_max_frames = 10;
  const ClipInput c = synth_clip(4, "anim");
  const ClipEntry e = report_clip(dir, c, {}, ro);
  ASSERT_TRUE(e.ok) << e.error;
  const Gif g = read_gif(read(fs::path(dir) / "clips/anim/animation.gif"));
  EXPECT_LE(g.frames.size(), 10u);
  EXPECT_GE(g.frames.size(), 5u);
  EXPECT_NE(read(fs::path(dir) / e.page).find("animation.gif"), std::string::npos);
}

TEST(Report, GridPlot) {
  Panel p;
  p.options.width = 300, p.options.height = 200;
  p.options.hlines.push_back({1.0});
  p.options.vlines.push_back({0.5});
  p.options.legend = false;
  p.series.push_back({"s", {0, 1, 2}, {0, 2, 1}});
  const std::string b = grid_plot_png_bytes({p, p, p}, 2, "grid");
  EXPECT_TRUE(is_png(b));
  // PNG IHDR: width 600 (2 columns), height 36 + 2 rows x 200.
  auto be32 = [&](std::size_t i) {
    return (static_cast<std::uint8_t>(b[i]) << 24) | (static_cast<std::uint8_t>(b[i + 1]) << 16) |
           (static_cast<std::uint8_t>(b[i + 2]) << 8) | static_cast<std::uint8_t>(b[i + 3]);
  };
  EXPECT_EQ(be32(16), 600u);
  EXPECT_EQ(be32(20), 436u);
}
