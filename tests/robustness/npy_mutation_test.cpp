// Damaged .npy images fed to npy::decode: every truncation, byte flips in the header and the data,
// header length fields out of range, changed shape digits and swapped dtypes. Each image must
// either decode to an array whose size agrees with its header and the file, or fail with an
// h3d::Error whose message starts with the file's name. Never a crash (the suite also runs under
// ASan/UBSan), never another exception. Seeds are fixed, so every run feeds the same images.

#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "tests/unit/formats/npy_builder.hpp"

namespace h3d {
namespace {

const std::string kName = "damaged/clip.npy";

struct Seed {
  std::string label;
  std::string bytes;
  std::size_t data_offset;
};

template <class T>
Seed make_seed(const std::vector<std::size_t>& shape, std::uint32_t salt) {
  std::size_t n = 1;
  for (std::size_t d : shape) n *= d;
  std::mt19937 rng(salt);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  std::vector<T> v(n);
  for (T& x : v) x = static_cast<T>(u(rng));
  Seed s;
  s.label = npy::shape_str(shape) + (sizeof(T) == 4 ? " float32" : " float64");
  npy::encode(shape, v.data(), s.bytes);
  s.data_offset = npy::parse_header(s.bytes.data(), s.bytes.size(), kName).data_offset;
  return s;
}

// The valid images the mutations start from: clips as HumanML3D stores them.
std::vector<Seed> seeds() {
  return {make_seed<float>({3, 263}, 1), make_seed<double>({2, 263}, 2),
          make_seed<float>({4, 22, 3}, 3), make_seed<double>({3, 22, 3}, 4),
          make_seed<float>({0, 263}, 5)};
}

struct Outcome {
  std::size_t decoded = 0, refused = 0;
};

// Decodes one image; records whether it decoded or was refused properly.
template <class T>
void feed(const std::string& bytes, Outcome& out) {
  npy::Array<T> a;
  try {
    npy::decode(bytes.data(), bytes.size(), kName, a);
  } catch (const Error& e) {
    const std::string what = e.what();
    ASSERT_EQ(what.rfind(kName + ": ", 0), 0u) << what;
    ASSERT_EQ(e.file(), kName);
    ASSERT_FALSE(e.problem().empty());
    ++out.refused;
    return;
  } catch (const std::exception& e) {
    FAIL() << "not an h3d::Error: " << e.what();
  }
  // Decoded: the array's size agrees with its shape, and the header's with the file's size.
  std::size_t n = 1;
  for (std::size_t d : a.shape) n *= d;
  ASSERT_EQ(a.data.size(), n);
  const npy::Header h = npy::parse_header(bytes.data(), bytes.size(), kName);
  ASSERT_EQ(h.shape, a.shape);
  ASSERT_EQ(h.count(), n);
  ASSERT_EQ(h.data_offset + n * static_cast<std::size_t>(h.dtype.size), bytes.size());
  ++out.decoded;
}

void feed_both(const std::string& bytes, Outcome& out) {
  feed<double>(bytes, out);
  feed<float>(bytes, out);
}

TEST(NpyMutations, EveryTruncationIsRefused) {
  for (const Seed& s : seeds()) {
    SCOPED_TRACE(s.label);
    Outcome o;
    for (std::size_t len = 0; len < s.bytes.size(); ++len) {
      feed<double>(s.bytes.substr(0, len), o);
      if (HasFatalFailure()) return;
    }
    EXPECT_EQ(o.decoded, 0u);
    EXPECT_EQ(o.refused, s.bytes.size());
    Outcome whole;
    feed<double>(s.bytes, whole);
    EXPECT_EQ(whole.decoded, 1u);
  }
}

TEST(NpyMutations, RandomByteFlipsInTheHeader) {
  std::mt19937_64 rng(0x5eed0001);
  std::size_t decoded = 0, refused = 0;
  for (const Seed& s : seeds()) {
    SCOPED_TRACE(s.label);
    std::uniform_int_distribution<std::size_t> pos(0, s.data_offset - 1);
    std::uniform_int_distribution<int> byte(0, 255), flips(1, 4);
    for (int iter = 0; iter < 3000; ++iter) {
      std::string m = s.bytes;
      for (int k = flips(rng); k > 0; --k) m[pos(rng)] = static_cast<char>(byte(rng));
      Outcome o;
      feed_both(m, o);
      if (HasFatalFailure()) return;
      decoded += o.decoded;
      refused += o.refused;
    }
  }
  // Most flips land in the padding (still valid); many break the header. Both must occur.
  EXPECT_GT(decoded, 0u);
  EXPECT_GT(refused, 0u);
}

TEST(NpyMutations, RandomByteFlipsInTheDataKeepTheShape) {
  std::mt19937_64 rng(0x5eed0002);
  for (const Seed& s : seeds()) {
    if (s.bytes.size() == s.data_offset) continue;  // no data
    SCOPED_TRACE(s.label);
    const npy::Header h = npy::parse_header(s.bytes.data(), s.bytes.size(), kName);
    std::uniform_int_distribution<std::size_t> pos(s.data_offset, s.bytes.size() - 1);
    std::uniform_int_distribution<int> byte(0, 255);
    for (int iter = 0; iter < 300; ++iter) {
      std::string m = s.bytes;
      for (int k = 0; k < 8; ++k) m[pos(rng)] = static_cast<char>(byte(rng));
      npy::Array<double> a;
      ASSERT_NO_THROW(npy::decode(m.data(), m.size(), kName, a));  // any bytes are some float
      ASSERT_EQ(a.shape, h.shape);
    }
  }
}

// Sets the header-length field of `bytes` (version 1.0: 2 bytes; else 4) to `len`.
std::string with_header_len(std::string bytes, std::uint64_t len) {
  const std::size_t n = bytes[6] == 1 ? 2 : 4;
  for (std::size_t i = 0; i < n; ++i) bytes[8 + i] = static_cast<char>((len >> (8 * i)) & 0xFF);
  return bytes;
}

// The same image as version 2.0 (4-byte header length).
std::string as_version2(const std::string& v1) {
  const std::size_t hlen = static_cast<unsigned char>(v1[8]) |
                           (static_cast<std::size_t>(static_cast<unsigned char>(v1[9])) << 8);
  return test::npy_header(v1.substr(10, hlen), 2, false) + v1.substr(10 + hlen);
}

TEST(NpyMutations, HeaderLengthFieldsOutOfRange) {
  std::mt19937_64 rng(0x5eed0003);
  for (const Seed& s : seeds()) {
    SCOPED_TRACE(s.label);
    const std::string v2 = as_version2(s.bytes);
    Outcome o;
    // Every small length, and lengths around the real one.
    const std::uint64_t real = s.data_offset - 10;
    for (std::uint64_t len = 0; len < 200; ++len) feed<double>(with_header_len(s.bytes, len), o);
    for (std::uint64_t len = real - 40; len < real + 40; ++len) {
      feed<double>(with_header_len(s.bytes, len), o);
      feed<double>(with_header_len(v2, len + 2), o);
    }
    for (std::uint64_t len : {0xFFFFull, 0xFFFEull, 0x8000ull, 0x7FFFull, 0x0100ull})
      feed<double>(with_header_len(s.bytes, len), o);
    for (std::uint64_t len : {0xFFFFFFFFull, 0x80000000ull, 0x7FFFFFFFull, 0x00100000ull,
                              0x00100001ull, 0x000FFFFFull, 0x00010000ull, 0ull, 1ull})
      feed<double>(with_header_len(v2, len), o);
    std::uniform_int_distribution<std::uint64_t> any(0, 0xFFFFFFFFull);
    for (int i = 0; i < 500; ++i) feed<double>(with_header_len(v2, any(rng)), o);
    if (HasFatalFailure()) return;
    // Only the true length decodes (met twice as 1.0 and once as 2.0): a shorter one still parses,
    // as the padding is cut, but then leaves bytes after the data; a longer one leaves too few.
    EXPECT_EQ(o.decoded, 3u);
  }
}

TEST(NpyMutations, ShapeDigitsChanged) {
  for (const Seed& s : seeds()) {
    SCOPED_TRACE(s.label);
    const std::size_t open = s.bytes.find("'shape': (") + 10, close = s.bytes.find(')', open);
    Outcome o;
    for (std::size_t p = open; p < close; ++p) {
      for (const char c : std::string("0123456789 ,-+Lx(")) {
        std::string m = s.bytes;
        m[p] = c;
        feed_both(m, o);
        // Inserted and deleted characters shift the header; its length field is kept.
        feed_both(s.bytes.substr(0, p) + c + s.bytes.substr(p), o);
      }
      feed_both(s.bytes.substr(0, p) + s.bytes.substr(p + 1), o);
      if (HasFatalFailure()) return;
    }
    // Huge and overflowing dimensions in place of the first one.
    for (const char* big : {"99999999999999999999", "18446744073709551615", "18446744073709551616",
                            "4294967296", "9223372036854775807", "0", "00000000000000000000001"}) {
      std::string m = s.bytes;
      const std::size_t comma = m.find(',', open);
      m.replace(open, comma - open, big);
      feed_both(m, o);
      if (HasFatalFailure()) return;
    }
    EXPECT_GT(o.refused, 0u);
  }
}

TEST(NpyMutations, DtypeStringsSwapped) {
  const char* descrs[] = {"<f2", ">f2", "<f4",  ">f4", "<f8",  ">f8",  "|i1", "<i2", ">i2",
                          "<i4", ">i4", "<i8",  ">i8", "|u1",  "<u2",  ">u4", "<u8", "|b1",
                          "|?",  "<c8", "<c16", "|O",  "<U3",  "|S4",  "|V4", "<M8", "<f16",
                          "<f3", "",    "<",    "f4",  "<f4 ", "<<f4", "<F4", "<i9"};
  std::size_t decoded = 0;
  for (const Seed& s : seeds()) {
    SCOPED_TRACE(s.label);
    const std::size_t at = s.bytes.find("'descr': '") + 10, end = s.bytes.find('\'', at);
    for (const char* d : descrs) {
      SCOPED_TRACE(d);
      std::string m = s.bytes;
      m.replace(at, end - at, d);
      // Keep the length field true to the header's new length.
      const std::size_t hlen =
          static_cast<unsigned char>(s.bytes[8]) +
          256 * static_cast<std::size_t>(static_cast<unsigned char>(s.bytes[9])) +
          std::string(d).size() - (end - at);
      Outcome o;
      feed_both(with_header_len(m, hlen), o);
      feed<std::int64_t>(with_header_len(m, hlen), o);
      feed<std::uint8_t>(with_header_len(m, hlen), o);
      if (HasFatalFailure()) return;
      decoded += o.decoded;
    }
  }
  EXPECT_GT(decoded, 0u);  // e.g. '<f4' -> '>f4' or '<i4' keeps the size and decodes
}

TEST(NpyMutations, RandomSplicesAnywhere) {
  std::mt19937_64 rng(0x5eed0004);
  for (const Seed& s : seeds()) {
    SCOPED_TRACE(s.label);
    std::uniform_int_distribution<int> byte(0, 255), op(0, 2), count(1, 16);
    Outcome o;
    for (int iter = 0; iter < 1500; ++iter) {
      std::string m = s.bytes;
      for (int k = count(rng); k > 0 && !m.empty(); --k) {
        std::uniform_int_distribution<std::size_t> pos(0, m.size() - 1);
        switch (op(rng)) {
          case 0:
            m[pos(rng)] = static_cast<char>(byte(rng));
            break;
          case 1:
            m.insert(pos(rng), 1, static_cast<char>(byte(rng)));
            break;
          default:
            m.erase(pos(rng), 1);
            break;
        }
      }
      feed<double>(m, o);
      if (HasFatalFailure()) return;
    }
    EXPECT_GT(o.refused, 0u);
  }
}

}  // namespace
}  // namespace h3d
