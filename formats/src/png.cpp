#include "formats/png.hpp"

#include <zlib.h>

#include <algorithm>
#include <array>
#include <cstdlib>
#include <vector>

#include "formats/error.hpp"

namespace h3d::png {
namespace {

void put32(std::string& o, std::uint32_t v) {
  for (int s = 24; s >= 0; s -= 8) o.push_back(static_cast<char>((v >> s) & 0xff));
}

void chunk(std::string& o, const char type[4], const unsigned char* data, std::size_t n) {
  put32(o, static_cast<std::uint32_t>(n));
  const std::size_t at = o.size();
  o.append(type, 4);
  if (n) o.append(reinterpret_cast<const char*>(data), n);
  const uLong crc =
      crc32(0L, reinterpret_cast<const Bytef*>(o.data() + at), static_cast<uInt>(n + 4));
  put32(o, static_cast<std::uint32_t>(crc));
}

// |v| of a filtered byte read as signed: the cost of the usual heuristic.
inline std::uint32_t magnitude(std::uint8_t v) { return v < 128 ? v : 256u - v; }

// Bytes [from, to) of a row filtered with each of the 5 filter types (a the byte to the left, b
// above, c above-left; a = c = 0 in the first pixel), their costs added. Branch-free (the Paeth
// choice as selects) over restrict pointers, so that it vectorises. kFirst: the first pixel's bytes.
template <bool kFirst>
void filter_span(const std::uint8_t* __restrict cur, const std::uint8_t* __restrict prev,
                 std::size_t from, std::size_t to, std::uint8_t* __restrict f0,
                 std::uint8_t* __restrict f1, std::uint8_t* __restrict f2,
                 std::uint8_t* __restrict f3, std::uint8_t* __restrict f4, std::uint32_t* cost) {
  constexpr std::size_t bpp = 3;
  std::uint32_t c0 = 0, c1 = 0, c2 = 0, c3 = 0, c4 = 0;
  for (std::size_t i = from; i < to; ++i) {
    const int x = cur[i], b = prev[i];
    const int a = kFirst ? 0 : cur[i - bpp], c = kFirst ? 0 : prev[i - bpp];
    const int pa = std::abs(b - c), pb = std::abs(a - c), pc = std::abs(a + b - 2 * c);
    const int pred = pa <= pb && pa <= pc ? a : (pb <= pc ? b : c);
    const auto v0 = static_cast<std::uint8_t>(x), v1 = static_cast<std::uint8_t>(x - a),
               v2 = static_cast<std::uint8_t>(x - b),
               v3 = static_cast<std::uint8_t>(x - ((a + b) >> 1)),
               v4 = static_cast<std::uint8_t>(x - pred);
    f0[i] = v0, f1[i] = v1, f2[i] = v2, f3[i] = v3, f4[i] = v4;
    c0 += magnitude(v0), c1 += magnitude(v1), c2 += magnitude(v2), c3 += magnitude(v3),
        c4 += magnitude(v4);
  }
  cost[0] += c0, cost[1] += c1, cost[2] += c2, cost[3] += c3, cost[4] += c4;
}

// Row `cur` filtered with each of the 5 filter types (prev = the row above, zeros for the first);
// out gets the filter byte and the filtered row with the smallest sum of |signed byte| (the usual
// heuristic: small residues compress best; ties to the lower type).
void filter_row(const std::uint8_t* cur, const std::uint8_t* prev, std::size_t n,
                std::array<std::vector<std::uint8_t>, 5>& tmp, std::uint8_t* out) {
  constexpr std::size_t bpp = 3, block = std::size_t{1} << 24;  // 32-bit costs: <= 128 a byte
  std::uint64_t total[5] = {};
  for (std::size_t at = 0; at < n; at += block) {
    const std::size_t end = std::min(n, at + block), mid = std::min(end, std::max(at, bpp));
    std::uint32_t cost[5] = {};
    // The first pixel apart, so that the main span has no branch on i.
    filter_span<true>(cur, prev, at, mid, tmp[0].data(), tmp[1].data(), tmp[2].data(), tmp[3].data(),
                tmp[4].data(), cost);
    filter_span<false>(cur, prev, mid, end, tmp[0].data(), tmp[1].data(), tmp[2].data(), tmp[3].data(),
                tmp[4].data(), cost);
    for (int k = 0; k < 5; ++k) total[k] += cost[k];
  }
  std::size_t best = 0;
  for (std::size_t k = 1; k < 5; ++k)
    if (total[k] < total[best]) best = k;
  out[0] = static_cast<std::uint8_t>(best);
  std::copy(tmp[best].begin(), tmp[best].end(), out + 1);
}

}  // namespace

std::string encode_rgb(const std::uint8_t* rgb, int width, int height, std::size_t stride) {
  // PNG allows 2^31-1; the filtered image must also fit zlib's 32-bit counters.
  if (width <= 0 || height <= 0)
    throw Error("PNG: the image size " + std::to_string(width) + "x" + std::to_string(height) +
                " is empty");
  const std::size_t row = 3 * static_cast<std::size_t>(width);
  const std::size_t raw_size = (row + 1) * static_cast<std::size_t>(height);
  if (raw_size > 0xFFFF0000u)
    throw Error("PNG: the image " + std::to_string(width) + "x" + std::to_string(height) +
                " is too large");
  if (stride == 0) stride = row;
  if (stride < row) throw Error("PNG: the row stride is shorter than a row");
  if (!rgb) throw Error("PNG: no pixels");

  std::vector<std::uint8_t> raw(raw_size);
  std::array<std::vector<std::uint8_t>, 5> tmp;
  for (auto& t : tmp) t.resize(row);
  const std::vector<std::uint8_t> zeros(row, 0);
  for (std::size_t y = 0; y < static_cast<std::size_t>(height); ++y)
    filter_row(rgb + y * stride, y ? rgb + (y - 1) * stride : zeros.data(), row, tmp,
               raw.data() + y * (row + 1));

  // Level 3 with the default strategy: figures (flat colours, thin lines) compress within a few
  // percent of level 9 at a fraction of its time.
  z_stream z{};
  if (deflateInit2(&z, 3, Z_DEFLATED, 15, 8, Z_DEFAULT_STRATEGY) != Z_OK)
    throw Error("PNG: zlib could not be initialised");
  std::vector<std::uint8_t> idat(deflateBound(&z, static_cast<uLong>(raw_size)));
  z.next_in = raw.data();
  z.avail_in = static_cast<uInt>(raw_size);
  z.next_out = idat.data();
  z.avail_out = static_cast<uInt>(idat.size());
  const int rc = deflate(&z, Z_FINISH);
  const std::size_t packed = z.total_out;
  deflateEnd(&z);
  if (rc != Z_STREAM_END) throw Error("PNG: zlib could not compress the image");

  std::string o("\x89PNG\r\n\x1a\n", 8);
  std::string ihdr;
  put32(ihdr, static_cast<std::uint32_t>(width));
  put32(ihdr, static_cast<std::uint32_t>(height));
  ihdr += std::string("\x08\x02\x00\x00\x00", 5);  // 8 bits, RGB, deflate, adaptive, no interlace
  chunk(o, "IHDR", reinterpret_cast<const unsigned char*>(ihdr.data()), ihdr.size());
  constexpr std::size_t kMaxChunk = 1 << 20;
  for (std::size_t at = 0; at < packed; at += kMaxChunk)
    chunk(o, "IDAT", idat.data() + at, std::min(kMaxChunk, packed - at));
  chunk(o, "IEND", nullptr, 0);
  return o;
}

}  // namespace h3d::png
