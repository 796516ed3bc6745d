// png::encode_rgb: a small PNG reader here (chunks, CRCs, zlib's uncompress, the 5 row filters)
// decodes the output, and the pixels must come back exactly.

#include <gtest/gtest.h>
#include <zlib.h>

#include <cstdint>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "formats/error.hpp"
#include "formats/png.hpp"

namespace h3d {
namespace {

struct Decoded {
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;
  std::vector<int> filters;  // the filter type of each row
  int idat_chunks = 0;
};

std::uint32_t be32(const std::string& s, std::size_t at) {
  std::uint32_t v = 0;
  for (std::size_t i = 0; i < 4; ++i) v = (v << 8) | static_cast<std::uint8_t>(s.at(at + i));
  return v;
}

// Strict reader of what encode_rgb writes: signature, IHDR (8-bit RGB, no interlace), IDAT*, IEND,
// every CRC checked. Failures are test failures (ADD_FAILURE) and leave width 0.
Decoded decode(const std::string& png) {
  Decoded d;
  if (png.compare(0, 8, std::string("\x89PNG\r\n\x1a\n", 8)) != 0) {
    ADD_FAILURE() << "no PNG signature";
    return d;
  }
  std::string zdata;
  bool ihdr = false, iend = false;
  std::size_t at = 8;
  while (at < png.size()) {
    const std::uint32_t n = be32(png, at);
    const std::string type = png.substr(at + 4, 4);
    const std::string data = png.substr(at + 8, n);
    const uLong crc = crc32(0L, reinterpret_cast<const Bytef*>(png.data() + at + 4), n + 4);
    EXPECT_EQ(be32(png, at + 8 + n), crc) << "CRC of chunk " << type;
    at += 12 + n;
    if (type == "IHDR") {
      EXPECT_FALSE(ihdr);
      EXPECT_EQ(n, 13u);
      d.width = static_cast<int>(be32(data, 0));
      d.height = static_cast<int>(be32(data, 4));
      EXPECT_EQ(data.substr(8), std::string("\x08\x02\x00\x00\x00", 5));
      ihdr = true;
    } else if (type == "IDAT") {
      EXPECT_TRUE(ihdr);
      zdata += data;
      ++d.idat_chunks;
    } else if (type == "IEND") {
      EXPECT_EQ(n, 0u);
      iend = true;
      EXPECT_EQ(at, png.size()) << "bytes after IEND";
      break;
    } else {
      ADD_FAILURE() << "unexpected chunk " << type;
    }
  }
  if (!ihdr || !iend) {
    ADD_FAILURE() << "IHDR or IEND missing";
    d.width = 0;
    return d;
  }
  const std::size_t row = 3 * static_cast<std::size_t>(d.width);
  std::vector<std::uint8_t> raw((row + 1) * static_cast<std::size_t>(d.height));
  uLongf raw_n = static_cast<uLongf>(raw.size());
  if (uncompress(raw.data(), &raw_n, reinterpret_cast<const Bytef*>(zdata.data()),
                 static_cast<uLong>(zdata.size())) != Z_OK ||
      raw_n != raw.size()) {
    ADD_FAILURE() << "the image data do not inflate to " << raw.size() << " bytes";
    d.width = 0;
    return d;
  }
  d.rgb.assign(row * static_cast<std::size_t>(d.height), 0);
  for (std::size_t y = 0; y < static_cast<std::size_t>(d.height); ++y) {
    const int f = raw[y * (row + 1)];
    d.filters.push_back(f);
    const std::uint8_t* in = raw.data() + y * (row + 1) + 1;
    std::uint8_t* out = d.rgb.data() + y * row;
    const std::uint8_t* up = y ? out - row : nullptr;
    for (std::size_t i = 0; i < row; ++i) {
      const int a = i >= 3 ? out[i - 3] : 0, b = up ? up[i] : 0, c = up && i >= 3 ? up[i - 3] : 0;
      int pred = 0;
      switch (f) {
        case 0:
          pred = 0;
          break;
        case 1:
          pred = a;
          break;
        case 2:
          pred = b;
          break;
        case 3:
          pred = (a + b) / 2;
          break;
        case 4: {
          const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
          pred = pa <= pb && pa <= pc ? a : (pb <= pc ? b : c);
          break;
        }
        default:
          ADD_FAILURE() << "filter type " << f;
          return d;
      }
      out[i] = static_cast<std::uint8_t>(in[i] + pred);
    }
  }
  return d;
}

std::vector<std::uint8_t> noise(int w, int h, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<std::uint8_t> v(3 * static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
  for (auto& b : v) b = static_cast<std::uint8_t>(rng() & 0xff);
  return v;
}

// A figure-like image: white, a gradient band, a few lines.
std::vector<std::uint8_t> figure(int w, int h) {
  std::vector<std::uint8_t> v(3 * static_cast<std::size_t>(w) * static_cast<std::size_t>(h), 255);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      std::uint8_t* p = v.data() + 3 * (static_cast<std::size_t>(y) * w + x);
      if (y % 17 == 3 || x % 29 == 5) p[0] = 40, p[1] = 40, p[2] = 40;
      if (y > h / 2)
        p[0] = static_cast<std::uint8_t>(x), p[1] = static_cast<std::uint8_t>(y),
        p[2] = static_cast<std::uint8_t>(x + y);
    }
  return v;
}

void expect_round_trip(const std::vector<std::uint8_t>& px, int w, int h) {
  const std::string png = png::encode_rgb(px.data(), w, h);
  const Decoded d = decode(png);
  ASSERT_EQ(d.width, w);
  ASSERT_EQ(d.height, h);
  EXPECT_TRUE(d.rgb == px) << w << "x" << h << ": the pixels differ";
}

TEST(Png, NoiseRoundTripsForOddAndTinySizes) {
  for (auto [w, h] : {std::pair{1, 1}, {2, 1}, {1, 2}, {3, 7}, {17, 5}, {101, 33}})
    expect_round_trip(noise(w, h, static_cast<unsigned>(w * 1000 + h)), w, h);
}

TEST(Png, FigureLikeImagesRoundTripWideAndTall) {
  for (auto [w, h] : {std::pair{4001, 3}, {5, 2999}, {900, 480}, {1, 1000}, {1000, 1}})
    expect_round_trip(figure(w, h), w, h);
}

TEST(Png, PicksSeveralFiltersAndCompressesFlatImages) {
  const int w = 640, h = 400;
  const std::vector<std::uint8_t> px = figure(w, h);
  const std::string png = png::encode_rgb(px.data(), w, h);
  const Decoded d = decode(png);
  ASSERT_EQ(d.width, w);
  std::vector<int> used(5, 0);
  for (int f : d.filters) ++used[static_cast<std::size_t>(f)];
  int kinds = 0;
  for (int n : used) kinds += n > 0;
  EXPECT_GE(kinds, 2) << "one filter for every row of a mixed image";
  EXPECT_LT(png.size(), px.size() / 4) << "a mostly flat figure should compress well";
  // A flat white image: deflate's longest match (258 bytes) bounds it near 1/1000 of the raw size.
  const std::vector<std::uint8_t> white(3 * 800 * 600, 255);
  EXPECT_LT(png::encode_rgb(white.data(), 800, 600).size(), white.size() / 150);
}

TEST(Png, LargeImagesSpanSeveralDataChunks) {
  const int w = 1100, h = 1000;  // noise: > 1 MiB compressed
  const std::vector<std::uint8_t> px = noise(w, h, 5);
  const Decoded d = decode(png::encode_rgb(px.data(), w, h));
  ASSERT_EQ(d.width, w);
  EXPECT_GE(d.idat_chunks, 2);
  EXPECT_TRUE(d.rgb == px);
}

TEST(Png, StrideSkipsRowPadding) {
  const int w = 5, h = 4;
  const std::vector<std::uint8_t> px = noise(w, h, 9);
  std::vector<std::uint8_t> padded;
  for (int y = 0; y < h; ++y) {
    padded.insert(padded.end(), px.begin() + 3 * w * y, px.begin() + 3 * w * (y + 1));
    padded.insert(padded.end(), 7, 0xAB);
  }
  const Decoded d = decode(png::encode_rgb(padded.data(), w, h, 3 * w + 7));
  EXPECT_TRUE(d.rgb == px);
}

TEST(Png, DeterministicBytes) {
  const std::vector<std::uint8_t> px = figure(300, 200);
  EXPECT_EQ(png::encode_rgb(px.data(), 300, 200), png::encode_rgb(px.data(), 300, 200));
}

TEST(Png, BadSizesAreErrors) {
  const std::vector<std::uint8_t> px(12, 0);
  EXPECT_THROW(png::encode_rgb(px.data(), 0, 1), Error);
  EXPECT_THROW(png::encode_rgb(px.data(), 2, -1), Error);
  EXPECT_THROW(png::encode_rgb(px.data(), 2, 2, 5), Error);
  EXPECT_THROW(png::encode_rgb(nullptr, 2, 2), Error);
  EXPECT_THROW(png::encode_rgb(px.data(), 100000, 100000), Error);
}

}  // namespace
}  // namespace h3d
