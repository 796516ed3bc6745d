// The .npy reader and writer: round trips, every header form numpy writes, the writer's exact
// format, and every class of bad input with a message that names the file.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "tests/support/test_support.hpp"
#include "tests/unit/formats/npy_builder.hpp"

namespace fs = std::filesystem;

namespace h3d {
namespace {

using npy::Array;
using test::npy_dict;
using test::npy_header;
using test::npy_image;
using test::raw_bytes;

const std::string kName = "some/folder/clip.npy";

template <class T>
Array<T> decode(const std::string& bytes, const std::string& name = kName) {
  Array<T> a;
  npy::decode(bytes.data(), bytes.size(), name, a);
  return a;
}

// Decoding `bytes` (as T) throws an h3d::Error whose what() is "NAME: ..." and whose problem holds
// `needle`.
template <class T = double>
::testing::AssertionResult FailsWith(const std::string& bytes, const std::string& needle,
                                     const std::string& name = kName) {
  try {
    decode<T>(bytes, name);
  } catch (const Error& e) {
    const std::string what = e.what();
    if (what.rfind(name + ": ", 0) != 0)
      return ::testing::AssertionFailure() << "message does not start with the file name: " << what;
    if (e.file() != name) return ::testing::AssertionFailure() << "file() is '" << e.file() << "'";
    if (e.problem().find(needle) == std::string::npos)
      return ::testing::AssertionFailure() << "message lacks '" << needle << "': " << what;
    return ::testing::AssertionSuccess();
  } catch (const std::exception& e) {
    return ::testing::AssertionFailure() << "threw a non-h3d exception: " << e.what();
  }
  return ::testing::AssertionFailure() << "decoded without an error";
}

std::vector<std::vector<std::size_t>> round_trip_shapes() {
  return {{},
          {0},
          {1},
          {7},
          {2, 3},
          {0, 3},
          {3, 0},
          {2, 3, 4},
          {2, 0, 4},
          {1, 2, 3, 2},
          {2, 2, 0, 2},
          {2, 1, 3, 1, 2},
          {1, 1, 1, 1, 1},
          {2, 3, 0, 1, 2}};
}

std::size_t count_of(const std::vector<std::size_t>& shape) {
  std::size_t n = 1;
  for (std::size_t d : shape) n *= d;
  return n;
}

// Values of type T that cover the type's extremes and ordinary values.
template <class T>
std::vector<T> sample_values(std::size_t n) {
  std::vector<T> v(n);
  for (std::size_t i = 0; i < n; ++i) {
    if constexpr (std::is_floating_point_v<T>) {
      const T special[] = {
          std::numeric_limits<T>::max(),        std::numeric_limits<T>::lowest(),
          std::numeric_limits<T>::denorm_min(), -T(0),
          std::numeric_limits<T>::infinity(),   -std::numeric_limits<T>::infinity(),
          std::numeric_limits<T>::epsilon()};
      v[i] = i < 7 ? special[i] : static_cast<T>(0.25 * static_cast<double>(i) - 3.1);
    } else {
      const T special[] = {std::numeric_limits<T>::max(), std::numeric_limits<T>::min(), T(0)};
      v[i] = i < 3 ? special[i] : static_cast<T>(i * 37 % 251);
    }
  }
  return v;
}

// Bit-for-bit equality (so that -0.0 and NaN payloads count), empty vectors included.
template <class T>
bool same_bits(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() &&
         (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

// --- Round trips ---------------------------------------------------------------------------------

template <class T>
class NpyRoundTrip : public ::testing::Test {};
using RoundTripTypes = ::testing::Types<float, double, std::int64_t, std::int32_t, std::uint8_t>;
TYPED_TEST_SUITE(NpyRoundTrip, RoundTripTypes);

TYPED_TEST(NpyRoundTrip, EveryRankAndZeroSizeDimsComeBackBitForBit) {
  using T = TypeParam;
  for (const auto& shape : round_trip_shapes()) {
    SCOPED_TRACE(npy::shape_str(shape));
    const std::vector<T> values = sample_values<T>(count_of(shape));
    std::string bytes;
    npy::encode(shape, values.data(), bytes);
    const Array<T> back = decode<T>(bytes);
    EXPECT_EQ(back.shape, shape);
    ASSERT_EQ(back.data.size(), values.size());
    EXPECT_TRUE(same_bits(back.data, values));
  }
}

TYPED_TEST(NpyRoundTrip, SaveAndLoadThroughAFile) {
  using T = TypeParam;
  const std::string dir = test::scratch_dir();
  const std::vector<std::size_t> shape{3, 4, 2};
  const std::vector<T> values = sample_values<T>(24);
  const std::string path = dir + "/a/b/out.npy";  // parent folders are created
  npy::save(path, shape, values.data());
  const Array<T> back = npy::load<T>(path);
  EXPECT_EQ(back.shape, shape);
  EXPECT_TRUE(same_bits(back.data, values));
  const npy::Header h = npy::load_header(path);
  EXPECT_EQ(h.shape, shape);
  EXPECT_EQ(h.major, 1);
  EXPECT_EQ(h.data_offset % 64, 0u);
}

TEST(NpyRoundTrip, BoolWritesB1AndReadsAsZeroOrOne) {
  const bool values[] = {true, false, false, true, true, false};
  std::string bytes;
  npy::encode<bool>({2, 3}, values, bytes);
  const npy::Header h = npy::parse_header(bytes.data(), bytes.size(), kName);
  EXPECT_EQ(h.dtype.str(), "|b1");
  EXPECT_EQ(h.dtype.kind, npy::Kind::kBool);
  const Array<std::uint8_t> u = decode<std::uint8_t>(bytes);
  EXPECT_EQ(u.data, (std::vector<std::uint8_t>{1, 0, 0, 1, 1, 0}));
  const Array<double> d = decode<double>(bytes);
  EXPECT_EQ(d.data, (std::vector<double>{1, 0, 0, 1, 1, 0}));
}

TEST(NpyRoundTrip, NaNPayloadSurvivesFloat32AndFloat64) {
  const float f[] = {std::numeric_limits<float>::quiet_NaN(),
                     -std::numeric_limits<float>::quiet_NaN()};
  std::string bytes;
  npy::encode<float>({2}, f, bytes);
  const Array<float> a = decode<float>(bytes);
  EXPECT_EQ(std::memcmp(a.data.data(), f, sizeof f), 0);
  const double d[] = {std::numeric_limits<double>::quiet_NaN()};
  npy::encode<double>({1}, d, bytes);
  const Array<double> b = decode<double>(bytes);
  EXPECT_TRUE(std::isnan(b.data[0]));
}

// --- The writer's format -------------------------------------------------------------------------

TEST(NpyWriter, WritesStandardVersion1HeaderPaddedTo64) {
  const std::vector<std::pair<std::vector<std::size_t>, std::string>> cases = {
      {{}, "()"}, {{5}, "(5,)"}, {{170, 263}, "(170, 263)"}, {{3, 22, 3}, "(3, 22, 3)"}};
  for (const auto& [shape, text] : cases) {
    SCOPED_TRACE(text);
    const std::vector<float> v(count_of(shape), 1.5f);
    std::string bytes;
    npy::encode(shape, v.data(), bytes);
    ASSERT_GE(bytes.size(), 10u);
    EXPECT_EQ(bytes.substr(0, 6), std::string("\x93NUMPY", 6));
    EXPECT_EQ(bytes[6], '\x01');
    EXPECT_EQ(bytes[7], '\x00');
    const std::size_t hlen = static_cast<unsigned char>(bytes[8]) |
                             (static_cast<std::size_t>(static_cast<unsigned char>(bytes[9])) << 8);
    EXPECT_EQ((10 + hlen) % 64, 0u);
    EXPECT_EQ(bytes.size(), 10 + hlen + 4 * v.size());
    const std::string header = bytes.substr(10, hlen);
    const std::string dict = "{'descr': '<f4', 'fortran_order': False, 'shape': " + text + ", }";
    EXPECT_EQ(header.substr(0, dict.size()), dict);
    EXPECT_EQ(header.back(), '\n');
    EXPECT_EQ(header.find_first_not_of(' ', dict.size()), hlen - 1);  // spaces, then the newline
  }
}

TEST(NpyWriter, DescrOfEveryWritableType) {
  std::string bytes;
  const double d = 1;
  const float f = 1;
  const std::int64_t i8 = 1;
  const std::int32_t i4 = 1;
  const std::uint8_t u1 = 1;
  const bool b = true;
  auto descr = [&] { return npy::parse_header(bytes.data(), bytes.size(), kName).dtype.str(); };
  npy::encode<double>({1}, &d, bytes);
  EXPECT_EQ(descr(), "<f8");
  npy::encode<float>({1}, &f, bytes);
  EXPECT_EQ(descr(), "<f4");
  npy::encode<std::int64_t>({1}, &i8, bytes);
  EXPECT_EQ(descr(), "<i8");
  npy::encode<std::int32_t>({1}, &i4, bytes);
  EXPECT_EQ(descr(), "<i4");
  npy::encode<std::uint8_t>({1}, &u1, bytes);
  EXPECT_EQ(descr(), "|u1");
  npy::encode<bool>({1}, &b, bytes);
  EXPECT_EQ(descr(), "|b1");
}

// A header only exceeds 65535 bytes with thousands of dimensions, which neither numpy nor h3d reads
// (both stop at 32); the writer's choice of version is still checked on the bytes it produces.
TEST(NpyWriter, SwitchesToVersion2ExactlyWhenVersion1CannotHoldTheHeader) {
  bool saw_v1 = false, saw_v2 = false;
  for (std::size_t rank = 21790; rank <= 21850; ++rank) {
    SCOPED_TRACE(rank);
    const std::vector<std::size_t> shape(rank, 1);
    const float v = 2.0f;
    std::string bytes;
    npy::encode(shape, &v, bytes);
    const int major = bytes[6];
    const std::size_t len_bytes = major == 1 ? 2 : 4;
    std::size_t hlen = 0;
    for (std::size_t i = 0; i < len_bytes; ++i)
      hlen |= static_cast<std::size_t>(static_cast<unsigned char>(bytes[8 + i])) << (8 * i);
    const std::size_t offset = 8 + len_bytes + hlen;
    EXPECT_EQ(offset % 64, 0u);
    EXPECT_EQ(bytes.size(), offset + 4);
    const std::string header = bytes.substr(8 + len_bytes, hlen);
    const std::size_t dict_len = header.rfind('}') + 1;
    EXPECT_EQ(header.back(), '\n');
    // The smallest version-1.0 header holding this dict, padded to a multiple of 64.
    const std::size_t v1_total = 10 + dict_len + 1;
    const std::size_t v1_hlen = v1_total + (64 - v1_total % 64) % 64 - 10;
    EXPECT_EQ(major, v1_hlen <= 65535 ? 1 : 2);
    (major == 1 ? saw_v1 : saw_v2) = true;
    if (major == 2) {
      EXPECT_TRUE(FailsWith<float>(bytes, "more than 32 dimensions"));
    }
  }
  EXPECT_TRUE(saw_v1);
  EXPECT_TRUE(saw_v2);
}

// --- Headers numpy (and older numpys) write ------------------------------------------------------

TEST(NpyHeader, Versions1To3ReadTheSame) {
  const std::vector<double> v{1.5, -2.25, 3.0, 4.125, 0, 1e300};
  for (int major : {1, 2, 3}) {
    SCOPED_TRACE(major);
    const std::string bytes = npy_image("<f8", false, "(2, 3)", raw_bytes(v, false), major);
    const npy::Header h = npy::parse_header(bytes.data(), bytes.size(), kName);
    EXPECT_EQ(h.major, major);
    EXPECT_EQ(h.minor, 0);
    EXPECT_EQ(h.data_offset, bytes.size() - 48);
    const Array<double> a = decode<double>(bytes);
    EXPECT_EQ(a.shape, (std::vector<std::size_t>{2, 3}));
    EXPECT_EQ(a.data, v);
  }
}

TEST(NpyHeader, Version2And3HeadersLongerThan65535Bytes) {
  const std::vector<float> v{1, 2, 3};
  std::string dict = npy_dict("<f4", false, "(3,)");
  dict.append(70000, ' ');
  for (int major : {2, 3}) {
    const std::string bytes = npy_header(dict, major) + raw_bytes(v, false);
    const Array<float> a = decode<float>(bytes);
    EXPECT_EQ(a.data, v);
  }
}

TEST(NpyHeader, BothByteOrdersOfFloat32AndFloat64) {
  const std::vector<float> f{1.0f, -0.5f, 3.25e-20f, std::numeric_limits<float>::max()};
  // Float64 values within float32's range, so that narrowing them is defined.
  const std::vector<double> d{1.0, -0.5, 3.25e-200, -1.5e38};
  for (bool big : {false, true}) {
    SCOPED_TRACE(big ? "big-endian" : "little-endian");
    const std::string f4 = npy_image(big ? ">f4" : "<f4", false, "(4,)", raw_bytes(f, big));
    const std::string f8 = npy_image(big ? ">f8" : "<f8", false, "(4,)", raw_bytes(d, big));
    EXPECT_EQ(decode<float>(f4).data, f);
    const Array<double> f4d = decode<double>(f4);
    for (std::size_t i = 0; i < f.size(); ++i) EXPECT_EQ(f4d.data[i], static_cast<double>(f[i]));
    EXPECT_EQ(decode<double>(f8).data, d);
    const Array<float> f8f = decode<float>(f8);
    for (std::size_t i = 0; i < d.size(); ++i) EXPECT_EQ(f8f.data[i], static_cast<float>(d[i]));
  }
}

TEST(NpyHeader, Float16NormalSubnormalInfNaNBothOrders) {
  struct Case {
    std::uint16_t bits;
    double value;
  };
  const std::vector<Case> cases = {
      {0x0000, 0.0},
      {0x8000, -0.0},
      {0x0001, std::ldexp(1.0, -24)},  // smallest subnormal
      {0x0002, std::ldexp(1.0, -23)},
      {0x0155, 341 * std::ldexp(1.0, -24)},   // a subnormal with several bits
      {0x03FF, 1023 * std::ldexp(1.0, -24)},  // largest subnormal
      {0x8001, -std::ldexp(1.0, -24)},
      {0x0400, std::ldexp(1.0, -14)},  // smallest normal
      {0x3C00, 1.0},
      {0x3C01, 1.0 + std::ldexp(1.0, -10)},
      {0xC000, -2.0},
      {0x3555, 0.333251953125},
      {0x7BFF, 65504.0},  // largest finite
      {0x7C00, std::numeric_limits<double>::infinity()},
      {0xFC00, -std::numeric_limits<double>::infinity()},
  };
  std::vector<std::uint16_t> bits;
  for (const Case& c : cases) bits.push_back(c.bits);
  bits.push_back(0x7E00);  // quiet NaN
  bits.push_back(0xFD01);  // negative NaN with a payload
  for (bool big : {false, true}) {
    SCOPED_TRACE(big ? "big-endian" : "little-endian");
    const std::string bytes = npy_image(big ? ">f2" : "<f2", false, "(17,)", raw_bytes(bits, big));
    const Array<double> d = decode<double>(bytes);
    const Array<float> f = decode<float>(bytes);
    ASSERT_EQ(d.data.size(), 17u);
    for (std::size_t i = 0; i < cases.size(); ++i) {
      SCOPED_TRACE(cases[i].bits);
      EXPECT_EQ(d.data[i], cases[i].value);
      EXPECT_EQ(std::signbit(d.data[i]), std::signbit(cases[i].value));
      EXPECT_EQ(f.data[i], static_cast<float>(cases[i].value));
    }
    EXPECT_TRUE(std::isnan(d.data[15]));
    EXPECT_TRUE(std::isnan(d.data[16]));
    EXPECT_TRUE(std::signbit(d.data[16]));
    EXPECT_TRUE(std::isnan(f.data[15]));
  }
}

template <class U>
void check_int_type(const std::string& code) {
  const std::vector<U> values{std::numeric_limits<U>::min(), std::numeric_limits<U>::max(), U(0),
                              U(1), static_cast<U>(std::numeric_limits<U>::max() / 3)};
  for (bool big : {false, true}) {
    const char order = sizeof(U) == 1 ? '|' : (big ? '>' : '<');
    const std::string descr = std::string(1, order) + code + std::to_string(sizeof(U));
    SCOPED_TRACE(descr);
    const std::string bytes = npy_image(descr, false, "(5,)", raw_bytes(values, big));
    const npy::Header h = npy::parse_header(bytes.data(), bytes.size(), kName);
    EXPECT_EQ(h.dtype.size, static_cast<int>(sizeof(U)));
    EXPECT_EQ(h.dtype.kind, std::is_signed_v<U> ? npy::Kind::kInt : npy::Kind::kUInt);
    EXPECT_EQ(h.dtype.str(), descr);
    const Array<double> d = decode<double>(bytes);
    for (std::size_t i = 0; i < values.size(); ++i)
      EXPECT_EQ(d.data[i], static_cast<double>(values[i]));
    if constexpr (!std::is_same_v<U, std::uint64_t>) {  // every other type fits int64
      const Array<std::int64_t> i8 = decode<std::int64_t>(bytes);
      for (std::size_t i = 0; i < values.size(); ++i)
        EXPECT_EQ(i8.data[i], static_cast<std::int64_t>(values[i]));
    } else {
      EXPECT_TRUE(FailsWith<std::int64_t>(bytes, "does not fit the requested integer type"));
      const std::vector<U> small{0, 1, U(1) << 62};
      const std::string ok = npy_image(descr, false, "(3,)", raw_bytes(small, big));
      EXPECT_EQ(decode<std::int64_t>(ok).data,
                (std::vector<std::int64_t>{0, 1, std::int64_t(1) << 62}));
    }
  }
}

TEST(NpyHeader, EveryIntegerWidthBothOrders) {
  check_int_type<std::int8_t>("i");
  check_int_type<std::int16_t>("i");
  check_int_type<std::int32_t>("i");
  check_int_type<std::int64_t>("i");
  check_int_type<std::uint8_t>("u");
  check_int_type<std::uint16_t>("u");
  check_int_type<std::uint32_t>("u");
  check_int_type<std::uint64_t>("u");
}

TEST(NpyHeader, IntegersConvertToNarrowerTypesOnlyWhenTheyFit) {
  const std::vector<std::int64_t> fits{0, 255, 7};
  const std::string a = npy_image("<i8", false, "(3,)", raw_bytes(fits, false));
  EXPECT_EQ(decode<std::uint8_t>(a).data, (std::vector<std::uint8_t>{0, 255, 7}));
  EXPECT_EQ(decode<std::int32_t>(a).data, (std::vector<std::int32_t>{0, 255, 7}));
  const std::vector<std::int64_t> too_big{1, 256};
  EXPECT_TRUE(FailsWith<std::uint8_t>(npy_image("<i8", false, "(2,)", raw_bytes(too_big, false)),
                                      "element 1 (256) does not fit"));
  const std::vector<std::int16_t> negative{-1};
  EXPECT_TRUE(FailsWith<std::uint8_t>(npy_image("<i2", false, "(1,)", raw_bytes(negative, false)),
                                      "does not fit"));
  const std::vector<std::int64_t> wide{std::int64_t(1) << 40};
  EXPECT_TRUE(FailsWith<std::int32_t>(npy_image(">i8", false, "(1,)", raw_bytes(wide, true)),
                                      "does not fit"));
  const std::vector<std::uint32_t> u{4000000000u};
  EXPECT_TRUE(FailsWith<std::int32_t>(npy_image("<u4", false, "(1,)", raw_bytes(u, false)),
                                      "does not fit"));
  EXPECT_EQ(decode<std::int64_t>(npy_image("<u4", false, "(1,)", raw_bytes(u, false))).data[0],
            4000000000);
}

TEST(NpyHeader, FloatDataIsNotReadAsIntegers) {
  const std::vector<float> f{1.0f};
  const std::string bytes = npy_image("<f4", false, "(1,)", raw_bytes(f, false));
  EXPECT_TRUE(FailsWith<std::int64_t>(bytes, "holds float32 data where integers are expected"));
  EXPECT_TRUE(FailsWith<std::uint8_t>(bytes, "float32"));
}

TEST(NpyHeader, BoolReadsAsZeroAndOne) {
  const std::vector<std::uint8_t> raw{0, 1, 1, 0, 2};  // any nonzero byte is True
  for (const char* descr : {"|b1", "|?"}) {
    SCOPED_TRACE(descr);
    const std::string bytes = npy_image(descr, false, "(5,)", raw_bytes(raw, false));
    EXPECT_EQ(npy::parse_header(bytes.data(), bytes.size(), kName).dtype.kind, npy::Kind::kBool);
    EXPECT_EQ(decode<std::uint8_t>(bytes).data, (std::vector<std::uint8_t>{0, 1, 1, 0, 1}));
    EXPECT_EQ(decode<double>(bytes).data, (std::vector<double>{0, 1, 1, 0, 1}));
    EXPECT_EQ(decode<std::int64_t>(bytes).data, (std::vector<std::int64_t>{0, 1, 1, 0, 1}));
  }
}

// Value of the element at C-order multi-index `idx`: its digits are the index, unique for dims
// < 10.
double index_value(const std::vector<std::size_t>& idx) {
  double v = 0;
  for (std::size_t k : idx) v = v * 10 + static_cast<double>(k);
  return v;
}

TEST(NpyHeader, FortranOrderRanks2To4ElementByElement) {
  const std::vector<std::vector<std::size_t>> shapes = {
      {2, 3}, {3, 1}, {4, 5}, {2, 3, 4}, {3, 1, 2}, {2, 3, 2, 4}, {3, 2, 1, 2}};
  for (const auto& shape : shapes) {
    SCOPED_TRACE(npy::shape_str(shape));
    const std::size_t n = count_of(shape), rank = shape.size();
    // Stored in Fortran order: the first index varies fastest.
    std::vector<double> stored(n);
    std::vector<std::size_t> idx(rank, 0);
    for (std::size_t f = 0; f < n; ++f) {
      stored[f] = index_value(idx);
      for (std::size_t k = 0; k < rank; ++k) {
        if (++idx[k] < shape[k]) break;
        idx[k] = 0;
      }
    }
    for (bool big : {false, true}) {
      const std::string bytes =
          npy_image(big ? ">f8" : "<f8", true, npy::shape_str(shape), raw_bytes(stored, big));
      EXPECT_TRUE(npy::parse_header(bytes.data(), bytes.size(), kName).fortran_order);
      const Array<double> a = decode<double>(bytes);
      ASSERT_EQ(a.shape, shape);
      // Walk C order: the last index varies fastest.
      std::vector<std::size_t> c(rank, 0);
      for (std::size_t i = 0; i < n; ++i) {
        ASSERT_EQ(a.data[i], index_value(c)) << "C position " << i;
        for (std::size_t k = rank; k-- > 0;) {
          if (++c[k] < shape[k]) break;
          c[k] = 0;
        }
      }
    }
    // The same through the integer path.
    std::vector<std::int32_t> stored_i(stored.begin(), stored.end());
    const Array<std::int64_t> ai = decode<std::int64_t>(
        npy_image("<i4", true, npy::shape_str(shape), raw_bytes(stored_i, false)));
    std::vector<std::size_t> c(rank, 0);
    for (std::size_t i = 0; i < n; ++i) {
      ASSERT_EQ(static_cast<double>(ai.data[i]), index_value(c));
      for (std::size_t k = rank; k-- > 0;) {
        if (++c[k] < shape[k]) break;
        c[k] = 0;
      }
    }
  }
}

TEST(NpyHeader, FortranOrderOfRanks0And1AndEmptyArrays) {
  const std::vector<double> v{1, 2, 3};
  EXPECT_EQ(decode<double>(npy_image("<f8", true, "(3,)", raw_bytes(v, false))).data, v);
  EXPECT_EQ(
      decode<double>(npy_image("<f8", true, "()", raw_bytes(std::vector<double>{7}, false))).data,
      std::vector<double>{7});
  const Array<double> e = decode<double>(npy_image("<f8", true, "(0, 3)", ""));
  EXPECT_EQ(e.shape, (std::vector<std::size_t>{0, 3}));
  EXPECT_TRUE(e.data.empty());
}

TEST(NpyHeader, Python2LongSuffixes) {
  const std::vector<float> v(6, 0.5f);
  const std::string bytes = npy_image("<f4", false, "(2L, 3L)", raw_bytes(v, false));
  EXPECT_EQ(decode<float>(bytes).shape, (std::vector<std::size_t>{2, 3}));
  const std::string one = npy_image("<f4", false, "(6L,)", raw_bytes(v, false));
  EXPECT_EQ(decode<float>(one).shape, (std::vector<std::size_t>{6}));
}

TEST(NpyHeader, DoubleQuotesWhitespaceKeyOrderAndNoPadding) {
  const std::vector<double> v{1, 2, 3, 4, 5, 6};
  const std::string data = raw_bytes(v, false);
  const std::vector<std::string> dicts = {
      R"({"descr": "<f8", "fortran_order": False, "shape": (2, 3)})",
      "{ 'descr' : '<f8' ,\t'fortran_order' :False ,\n 'shape' : ( 2 ,3 , ) , }",
      "{'shape': (2, 3), 'fortran_order': False, 'descr': '<f8'}",
      "  {'descr':'<f8','fortran_order':False,'shape':(2,3)}\r\n",
  };
  for (const std::string& d : dicts) {
    SCOPED_TRACE(d);
    for (bool pad : {true, false}) {
      const Array<double> a = decode<double>(npy_header(d, 1, pad) + data);
      EXPECT_EQ(a.shape, (std::vector<std::size_t>{2, 3}));
      EXPECT_EQ(a.data, v);
    }
  }
}

TEST(NpyHeader, NativeAndNotApplicableByteOrderMarks) {
  const std::vector<std::int16_t> v{-3, 300};
  EXPECT_EQ(decode<std::int64_t>(npy_image("=i2", false, "(2,)", raw_bytes(v, false))).data,
            (std::vector<std::int64_t>{-3, 300}));
  const std::vector<std::int8_t> b{-128, 127};
  EXPECT_EQ(decode<std::int64_t>(npy_image("|i1", false, "(2,)", raw_bytes(b, false))).data,
            (std::vector<std::int64_t>{-128, 127}));
}

TEST(NpyHeader, Rank32IsReadAndRank33IsRejected) {
  std::string s32 = "(", s33 = "(";
  for (int i = 0; i < 33; ++i) {
    if (i < 32) s32 += "1, ";
    s33 += "1, ";
  }
  const std::string one = raw_bytes(std::vector<float>{1.0f}, false);
  EXPECT_EQ(decode<float>(npy_image("<f4", false, s32 + ")", one)).rank(), 32u);
  EXPECT_TRUE(FailsWith(npy_image("<f4", false, s33 + ")", one), "more than 32 dimensions"));
}

// --- Bad input -----------------------------------------------------------------------------------

std::string valid_image() {
  std::vector<float> v(2 * 263);
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = static_cast<float>(i);
  std::string bytes;
  npy::encode<float>({2, 263}, v.data(), bytes);
  return bytes;
}

TEST(NpyErrors, BadMagic) {
  EXPECT_TRUE(FailsWith("hello, this is not an array at all", "bad magic"));
  EXPECT_TRUE(FailsWith(std::string("\x93NUMPZ\x01\x00", 8) + std::string(100, ' '), "bad magic"));
  EXPECT_TRUE(FailsWith(std::string("PK\x03\x04", 4) + std::string(60, '\0'), "zip archive"));
  EXPECT_TRUE(FailsWith(std::string("\x80\x04\x95", 3) + std::string(60, 'x'), "Python pickle"));
  EXPECT_TRUE(FailsWith("", "empty file"));
  EXPECT_TRUE(FailsWith("\x93", "truncated header"));
}

TEST(NpyErrors, UnknownVersions) {
  for (const auto& [major, minor] :
       std::vector<std::pair<int, int>>{{0, 0}, {4, 0}, {1, 1}, {2, 5}}) {
    std::string bytes = valid_image();
    bytes[6] = static_cast<char>(major);
    bytes[7] = static_cast<char>(minor);
    EXPECT_TRUE(FailsWith(bytes, "unsupported .npy format version " + std::to_string(major) + "." +
                                     std::to_string(minor)));
  }
}

TEST(NpyErrors, TruncatedAtEveryByteOffset) {
  for (const std::string& full :
       {valid_image(), npy_image("<f8", true, "(2, 2)", std::string(32, '\1'), 3)}) {
    const npy::Header h = npy::parse_header(full.data(), full.size(), kName);
    for (std::size_t len = 0; len < full.size(); ++len) {
      SCOPED_TRACE(len);
      const std::string cut = full.substr(0, len);
      if (len == 0)
        ASSERT_TRUE(FailsWith(cut, "empty file"));
      else if (len < h.data_offset)
        ASSERT_TRUE(FailsWith(cut, "truncated header"));
      else
        ASSERT_TRUE(FailsWith(cut, "truncated data"));
    }
    EXPECT_NO_THROW(decode<double>(full));
  }
}

TEST(NpyErrors, UnparsableHeaders) {
  const std::string data = raw_bytes(std::vector<float>{1, 2, 3}, false);
  const std::vector<std::string> bad = {
      "",
      "not a dict",
      "['descr', '<f4']",
      "{'descr': '<f4', 'fortran_order': False, 'shape': (3,), ",  // no closing brace
      "{descr: '<f4', 'fortran_order': False, 'shape': (3,)}",     // unquoted key
      "{'descr': '<f4' 'fortran_order': False, 'shape': (3,)}",    // missing comma
      "{'descr': '<f4', 'fortran_order': false, 'shape': (3,)}",
      "{'descr': '<f4', 'fortran_order': 0, 'shape': (3,)}",
      "{'descr': '<f4', 'fortran_order': False, 'shape': [3]}",
      "{'descr': '<f4', 'fortran_order': False, 'shape': (-3,)}",
      "{'descr': '<f4', 'fortran_order': False, 'shape': (3.0,)}",
      "{'descr': '<f4', 'fortran_order': False, 'shape': (3,,)}",
      "{'descr': '<f4', 'fortran_order': False, 'shape': (,)}",
      "{'descr': '<f4', 'fortran_order': False, 'shape': (3,}",
      "{'descr': '<f4, fortran_order: False, shape: (3,)}",  // unterminated string
      "{'descr': 4, 'fortran_order': False, 'shape': (3,)}",
      "{'descr': '<f4', 'fortran_order': False, 'shape': (3,)} trailing",
      "{'descr': '<f4', 'fortran_order': False, 'shape': (3,), 'extra': 1}",
      "{'de\\scr': '<f4', 'fortran_order': False, 'shape': (3,)}",
  };
  for (const std::string& d : bad) {
    SCOPED_TRACE(d);
    EXPECT_TRUE(FailsWith(npy_header(d) + data, "header does not parse"));
  }
}

TEST(NpyErrors, MissingKeysAreNamed) {
  const std::string data = raw_bytes(std::vector<float>{1, 2, 3}, false);
  EXPECT_TRUE(FailsWith(npy_header("{'fortran_order': False, 'shape': (3,)}") + data,
                        "missing key 'descr'"));
  EXPECT_TRUE(FailsWith(npy_header("{'descr': '<f4', 'shape': (3,)}") + data,
                        "missing key 'fortran_order'"));
  EXPECT_TRUE(FailsWith(npy_header("{'descr': '<f4', 'fortran_order': False}") + data,
                        "missing key 'shape'"));
  EXPECT_TRUE(FailsWith(npy_header("{}") + data, "missing key"));
}

TEST(NpyErrors, ShapeDisagreesWithFileSizeBothWays) {
  const std::string data = raw_bytes(std::vector<float>(6, 1.0f), false);
  // Too little data for the shape.
  EXPECT_TRUE(FailsWith(npy_image("<f4", false, "(2, 4)", data), "truncated data"));
  EXPECT_TRUE(FailsWith(npy_image("<f4", false, "(200, 22, 3)", data),
                        "truncated data: shape (200, 22, 3) float32 needs 52800 bytes, the file "
                        "has 24"));
  EXPECT_TRUE(FailsWith(npy_image("<f8", false, "(2, 3)", data), "truncated data"));
  EXPECT_TRUE(FailsWith(npy_image("<f4", false, "(7,)", data), "needs 28 bytes, the file has 24"));
  // More data than the shape holds.
  EXPECT_TRUE(FailsWith(npy_image("<f4", false, "(5,)", data), "4 bytes follow the array data"));
  EXPECT_TRUE(FailsWith(npy_image("<f4", false, "()", data), "disagrees with the file size"));
  EXPECT_TRUE(FailsWith(npy_image("<f4", false, "(0,)", data), "disagrees with the file size"));
  EXPECT_TRUE(FailsWith(npy_image("<f2", false, "(2, 3)", data), "disagrees with the file size"));
  EXPECT_TRUE(FailsWith(valid_image() + "x", "1 bytes follow"));
}

TEST(NpyErrors, OverflowingShapes) {
  const std::string data = raw_bytes(std::vector<float>(4, 1.0f), false);
  EXPECT_TRUE(FailsWith(npy_image("<f4", false, "(99999999999999999999999,)", data), "too large"));
  EXPECT_TRUE(FailsWith(npy_image("<f4", false, "(18446744073709551615,)", data),
                        "needs more than 18446744073709551615 bytes"));
  EXPECT_TRUE(FailsWith(npy_image("<f4", false, "(4294967296, 4294967296)", data), "overflows"));
  EXPECT_TRUE(FailsWith(npy_image("<f4", false, "(2, 4611686018427387904, 2)", data), "overflows"));
  // count * itemsize overflows although the count does not.
  EXPECT_TRUE(FailsWith(npy_image("<f8", false, "(4611686018427387904,)", data), "truncated data"));
  EXPECT_TRUE(FailsWith(npy_image("<f8", false, "(2305843009213693953, 8)", data), "overflows"));
}

TEST(NpyErrors, PickledObjectArrays) {
  const std::string bytes = npy_image("|O", false, "(3,)", std::string(24, '\0'));
  EXPECT_TRUE(FailsWith(bytes, "saved with allow_pickle: re-save the array with np.save"));
  EXPECT_TRUE(FailsWith(npy_image("<O8", false, "(3,)", std::string(24, '\0')), "allow_pickle"));
}

TEST(NpyErrors, UnsupportedDtypes) {
  struct Case {
    std::string descr;
    std::string needle;
  };
  const std::vector<Case> cases = {
      {"<c8", "complex numbers"},
      {"<c16", "complex numbers"},
      {">c8", "complex numbers"},
      {"<U5", "strings"},
      {"|S3", "strings"},
      {"|a4", "strings"},
      {"<M8[ns]", "dates or times"},
      {"<m8[s]", "dates or times"},
      {"|V8", "unsupported dtype '|V8'"},
      {"<f16", "unsupported dtype '<f16'"},
      {"<f1", "unsupported dtype"},
      {"<i3", "unsupported dtype"},
      {"<u16", "unsupported dtype"},
      {"|b2", "unsupported dtype"},
      {"<f", "unsupported dtype"},
      {"<", "unsupported dtype"},
      {"", "unsupported dtype"},
      {"<f4x", "unsupported dtype"},
      {"<x4", "unsupported dtype"},
      {"<f123", "unsupported dtype"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.descr);
    EXPECT_TRUE(FailsWith(npy_image(c.descr, false, "(2,)", std::string(32, '\0')), c.needle));
  }
}

TEST(NpyErrors, StructuredDtypes) {
  const std::string d1 =
      "{'descr': [('x', '<f4'), ('y', '<f4')], 'fortran_order': False, 'shape': (2,), }";
  EXPECT_TRUE(FailsWith(npy_header(d1) + std::string(16, '\0'), "structured array"));
  const std::string d2 = "{'descr': [('', '|V4')], 'fortran_order': False, 'shape': (2,), }";
  EXPECT_TRUE(FailsWith(npy_header(d2) + std::string(8, '\0'), "structured array"));
}

TEST(NpyErrors, HeaderLengthFieldsOutOfRange) {
  std::string bytes = valid_image();
  // Version 1.0: a length past the end of the file.
  bytes[8] = '\xFF';
  bytes[9] = '\xFF';
  EXPECT_TRUE(FailsWith(bytes, "truncated header"));
  // Zero: an empty header.
  bytes[8] = bytes[9] = '\0';
  EXPECT_TRUE(FailsWith(bytes, "header does not parse"));
  // Version 2.0 with a 4 GiB length.
  std::string v2 = npy_image("<f4", false, "(2,)", raw_bytes(std::vector<float>{1, 2}, false), 2);
  v2[8] = v2[9] = v2[10] = v2[11] = '\xFF';
  EXPECT_TRUE(FailsWith(v2, "not plausible"));
}

TEST(NpyErrors, MessagesQuotingTheHeaderArePrintable) {
  const std::string data(8, '\0');
  const std::vector<std::string> dicts = {
      "{'descr': '<\xb8\x01', 'fortran_order': False, 'shape': (2,)}",
      "{'\xff\xfe\x07': '<f4', 'fortran_order': False, 'shape': (2,)}",
      "{'descr': '<f4', 'fortran_order': False, 'shape': (2,)}\x1b[2J\xc3",
  };
  for (const std::string& d : dicts) {
    SCOPED_TRACE(d);
    try {
      decode<double>(npy_header(d) + data);
      ADD_FAILURE() << "decoded";
    } catch (const Error& e) {
      for (const char c : e.problem()) {
        ASSERT_GE(static_cast<unsigned char>(c), 32) << e.problem();
        ASSERT_LE(static_cast<unsigned char>(c), 126) << e.problem();
      }
    }
  }
}

TEST(NpyErrors, LoadNamesTheFileForFileSystemProblems) {
  const std::string dir = test::scratch_dir();
  const std::string missing = dir + "/missing.npy";
  try {
    npy::load<float>(missing);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), missing);
    EXPECT_NE(std::string(e.what()).find("no such file"), std::string::npos) << e.what();
  }
  try {
    npy::load<float>(dir);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), dir);
    EXPECT_NE(std::string(e.what()).find("folder"), std::string::npos) << e.what();
  }
  EXPECT_THROW(npy::load_header(missing), Error);
}

TEST(NpyErrors, LoadHeaderChecksTheHeaderAgainstTheFileSize) {
  const std::string dir = test::scratch_dir();
  const std::string path = dir + "/cut.npy";
  const std::string full = valid_image();
  test::write_file(path, full.substr(0, full.size() - 1));
  try {
    npy::load_header(path);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), path);
    EXPECT_NE(e.problem().find("truncated data"), std::string::npos) << e.what();
  }
  test::write_file(path, full);
  const npy::Header h = npy::load_header(path);
  EXPECT_EQ(h.shape, (std::vector<std::size_t>{2, 263}));
  EXPECT_EQ(h.dtype.str(), "<f4");
}

TEST(NpyMisc, ShapeStrPrintsLikeNumpy) {
  EXPECT_EQ(npy::shape_str({}), "()");
  EXPECT_EQ(npy::shape_str({3}), "(3,)");
  EXPECT_EQ(npy::shape_str({170, 263}), "(170, 263)");
}

TEST(NpyMisc, DTypeNamesAndEquality) {
  npy::DType a{npy::Kind::kFloat, 4, false}, b{npy::Kind::kFloat, 4, true};
  EXPECT_EQ(a.name(), "float32");
  EXPECT_EQ(b.str(), ">f4");
  EXPECT_FALSE(a == b);
  npy::DType u1{npy::Kind::kUInt, 1, false}, u1b{npy::Kind::kUInt, 1, true};
  EXPECT_TRUE(u1 == u1b);  // byte order does not matter for 1-byte types
  EXPECT_EQ(u1b.str(), "|u1");
  EXPECT_EQ((npy::DType{npy::Kind::kInt, 8, false}).name(), "int64");
  EXPECT_EQ((npy::DType{npy::Kind::kBool, 1, false}).name(), "bool");
}

}  // namespace
}  // namespace h3d
