#include "formats/npy.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <type_traits>

#include "formats/error.hpp"
#include "formats/files.hpp"

namespace h3d::npy {
namespace {

constexpr char kMagic[] = "\x93NUMPY";
constexpr std::size_t kMagicLen = 6;
constexpr std::size_t kMaxHeaderLen = 1 << 20;  // numpy writes < 100 bytes; anything huge is damage
constexpr std::size_t kMaxRank = 32;            // numpy's NPY_MAXDIMS

// Problems may quote header bytes, which can be anything: they are shown as printable ASCII, so
// that messages stay readable on a terminal and valid UTF-8 in JSON summaries.
[[noreturn]] void fail(const std::string& name, std::string problem) {
  for (char& c : problem)
    if (static_cast<unsigned char>(c) < 32 || static_cast<unsigned char>(c) > 126) c = '?';
  throw Error(name, problem);
}

std::uint32_t read_le(const char* p, int n) {
  std::uint32_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(p[i]);
  return v;
}

// --- A tiny parser for the Python dict literal numpy writes as the header.
// ---------------------------
class HeaderParser {
 public:
  HeaderParser(const std::string& text, const std::string& name) : s_(text), name_(name) {}

  void parse(Header& h) {
    bool have_descr = false, have_fortran = false, have_shape = false;
    ws();
    expect('{', "the header must start with '{'");
    for (;;) {
      ws();
      if (peek() == '}') {
        ++i_;
        break;
      }
      const std::string key = str("a key");
      ws();
      expect(':', "expected ':' after '" + key + "'");
      ws();
      if (key == "descr") {
        if (peek() == '[') bad_dtype_structured();
        h.dtype = parse_dtype(str("the descr value"));
        have_descr = true;
      } else if (key == "fortran_order") {
        h.fortran_order = boolean();
        have_fortran = true;
      } else if (key == "shape") {
        h.shape = tuple();
        have_shape = true;
      } else {
        fail(name_, "header does not parse: unexpected key '" + key + "'");
      }
      ws();
      if (peek() == ',') {
        ++i_;
        continue;
      }
      ws();
      if (peek() == '}') {
        ++i_;
        break;
      }
      syntax("expected ',' or '}' after the value of '" + key + "'");
    }
    while (i_ < s_.size() &&
           (s_[i_] == ' ' || s_[i_] == '\n' || s_[i_] == '\r' || s_[i_] == '\t' || s_[i_] == '\0'))
      ++i_;
    if (i_ != s_.size()) syntax("unexpected text after the closing '}'");
    if (!have_descr || !have_fortran || !have_shape)
      fail(name_, std::string("header does not parse: missing key '") +
                      (!have_descr     ? "descr"
                       : !have_fortran ? "fortran_order"
                                       : "shape") +
                      "'");
  }

 private:
  char peek() const { return i_ < s_.size() ? s_[i_] : '\0'; }
  void ws() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\n' || s_[i_] == '\r'))
      ++i_;
  }
  [[noreturn]] void syntax(const std::string& what) const {
    std::string shown = s_.substr(0, 120);
    for (char& c : shown)
      if (static_cast<unsigned char>(c) < 32 || static_cast<unsigned char>(c) > 126) c = '?';
    fail(name_, "header does not parse: " + what + " at offset " + std::to_string(i_) + " in \"" +
                    shown + "\"");
  }
  void expect(char c, const std::string& what) {
    if (peek() != c) syntax(what);
    ++i_;
  }
  std::string str(const std::string& what) {
    const char q = peek();
    if (q != '\'' && q != '"') syntax("expected a quoted string for " + what);
    ++i_;
    std::string out;
    while (i_ < s_.size() && s_[i_] != q) {
      if (s_[i_] == '\\') syntax("escapes are not expected in a header string");
      out += s_[i_++];
    }
    if (i_ >= s_.size()) syntax("unterminated string");
    ++i_;
    return out;
  }
  bool boolean() {
    if (s_.compare(i_, 4, "True") == 0) {
      i_ += 4;
      return true;
    }
    if (s_.compare(i_, 5, "False") == 0) {
      i_ += 5;
      return false;
    }
    syntax("expected True or False for fortran_order");
  }
  std::vector<std::size_t> tuple() {
    expect('(', "expected '(' to start the shape");
    std::vector<std::size_t> dims;
    for (;;) {
      ws();
      if (peek() == ')') {
        ++i_;
        break;
      }
      if (!(peek() >= '0' && peek() <= '9')) syntax("expected a non-negative integer in the shape");
      std::size_t v = 0;
      while (peek() >= '0' && peek() <= '9') {
        const std::size_t d = static_cast<std::size_t>(peek() - '0');
        if (v > (std::numeric_limits<std::size_t>::max() - d) / 10)
          fail(name_, "header gives a shape dimension too large to be real");
        v = v * 10 + d;
        ++i_;
      }
      if (peek() == 'L') ++i_;  // Python 2 long literal
      dims.push_back(v);
      if (dims.size() > kMaxRank)
        fail(name_,
             "header gives a shape with more than " + std::to_string(kMaxRank) + " dimensions");
      ws();
      if (peek() == ',') {
        ++i_;
        continue;
      }
      ws();
      if (peek() == ')') {
        ++i_;
        break;
      }
      syntax("expected ',' or ')' in the shape");
    }
    return dims;
  }
  [[noreturn]] void bad_dtype_structured() const {
    fail(name_,
         "unsupported dtype: a structured array (record fields); save a plain numeric array");
  }
  DType parse_dtype(const std::string& d) const {
    if (d.empty()) fail(name_, "unsupported dtype ''");
    std::size_t k = 0;
    DType t;
    t.big_endian = false;
    if (d[0] == '<' || d[0] == '|' || d[0] == '=') {
      k = 1;
    } else if (d[0] == '>') {
      t.big_endian = true;
      k = 1;
    }
    if (k >= d.size()) fail(name_, "unsupported dtype '" + d + "'");
    const char c = d[k];
    const std::string digits = d.substr(k + 1);
    if (c == 'O')
      fail(
          name_,
          "holds pickled Python objects (dtype object): saved with allow_pickle: re-save the array "
          "with np.save as a numeric array (e.g. np.save(f, np.asarray(x, dtype=np.float32)))");
    int size = 0;
    if (!digits.empty() && digits.size() <= 2 &&
        std::all_of(digits.begin(), digits.end(), [](char ch) { return ch >= '0' && ch <= '9'; }))
      size = std::stoi(digits);
    switch (c) {
      case 'f':
        t.kind = Kind::kFloat;
        if (size != 2 && size != 4 && size != 8)
          fail(name_, "unsupported dtype '" + d + "' (floats of 2, 4 or 8 bytes are supported)");
        break;
      case 'i':
      case 'u':
        t.kind = c == 'i' ? Kind::kInt : Kind::kUInt;
        if (size != 1 && size != 2 && size != 4 && size != 8)
          fail(name_, "unsupported dtype '" + d + "'");
        break;
      case 'b':
      case '?':
        t.kind = Kind::kBool;
        if (c == '?' && digits.empty()) size = 1;
        if (size != 1) fail(name_, "unsupported dtype '" + d + "'");
        break;
      case 'c':
        fail(name_, "unsupported dtype '" + d + "': complex numbers");
      case 'U':
      case 'S':
      case 'a':
        fail(name_, "unsupported dtype '" + d + "': strings, not numbers");
      case 'M':
      case 'm':
        fail(name_, "unsupported dtype '" + d + "': dates or times, not numbers");
      default:
        fail(name_, "unsupported dtype '" + d + "'");
    }
    t.size = size;
    return t;
  }

  const std::string& s_;
  const std::string& name_;
  std::size_t i_ = 0;
};

// --- Element conversion.
// -----------------------------------------------------------------------------

float half_to_float(std::uint16_t h) {
  const std::uint32_t sign = (h & 0x8000u) << 16;
  std::uint32_t exp = (h >> 10) & 0x1Fu;
  std::uint32_t man = h & 0x3FFu;
  std::uint32_t bits;
  if (exp == 0) {
    if (man == 0) {
      bits = sign;
    } else {  // subnormal: normalise
      int e = -1;
      do {
        ++e;
        man <<= 1;
      } while ((man & 0x400u) == 0);
      bits = sign | ((127 - 15 - e) << 23) | ((man & 0x3FFu) << 13);
    }
  } else if (exp == 31) {
    bits = sign | 0x7F800000u | (man << 13);
  } else {
    bits = sign | ((exp + 127 - 15) << 23) | (man << 13);
  }
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

template <class U>
U load_raw(const char* p, bool swap) {
  U v;
  if (!swap) {
    std::memcpy(&v, p, sizeof(U));
  } else {
    char b[sizeof(U)];
    for (std::size_t i = 0; i < sizeof(U); ++i) b[i] = p[sizeof(U) - 1 - i];
    std::memcpy(&v, b, sizeof(U));
  }
  return v;
}

template <class T, class S>
void convert_int(const char* src, std::size_t n, bool swap, T* dst, const std::string& name) {
  for (std::size_t i = 0; i < n; ++i) {
    const S v = load_raw<S>(src + i * sizeof(S), swap);
    if constexpr (std::is_integral_v<T>) {
      bool ok;
      if constexpr (std::is_signed_v<S> == std::is_signed_v<T>) {
        ok = v >= std::numeric_limits<T>::min() && v <= std::numeric_limits<T>::max();
      } else if constexpr (std::is_signed_v<S>) {  // signed -> unsigned
        ok = v >= 0 && static_cast<std::make_unsigned_t<S>>(v) <= std::numeric_limits<T>::max();
      } else {  // unsigned -> signed
        ok = v <= static_cast<std::make_unsigned_t<T>>(std::numeric_limits<T>::max());
      }
      if (!ok)
        fail(name, "element " + std::to_string(i) + " (" + std::to_string(v) +
                       ") does not fit the requested integer type");
    }
    dst[i] = static_cast<T>(v);
  }
}

// Element-wise conversion with the byte order fixed at compile time, so the loop vectorises.
template <class S, class T, bool Swap>
void convert_floats(const char* src, std::size_t n, T* dst) {
  for (std::size_t i = 0; i < n; ++i)
    dst[i] = static_cast<T>(load_raw<S>(src + sizeof(S) * i, Swap));
}

template <class T>
void convert(const DType& dt, const char* src, std::size_t n, T* dst, const std::string& name) {
  constexpr bool kHostLittle = true;  // x86_64 and aarch64 Linux; checked in a static test
  const bool swap = dt.size > 1 && (dt.big_endian == kHostLittle);
  if (dt.kind == Kind::kFloat) {
    if constexpr (!std::is_floating_point_v<T>) {
      fail(name, "holds " + dt.name() + " data where integers are expected");
    } else {
      if (dt.size == 4) {
        if (!swap && std::is_same_v<T, float>) {
          if (n) std::memcpy(dst, src, n * 4);  // dst is null for an empty array
        } else {
          swap ? convert_floats<float, T, true>(src, n, dst)
               : convert_floats<float, T, false>(src, n, dst);
        }
      } else if (dt.size == 8) {
        if (!swap && std::is_same_v<T, double>) {
          if (n) std::memcpy(dst, src, n * 8);  // dst is null for an empty array
        } else {
          swap ? convert_floats<double, T, true>(src, n, dst)
               : convert_floats<double, T, false>(src, n, dst);
        }
      } else {
        for (std::size_t i = 0; i < n; ++i)
          dst[i] = static_cast<T>(half_to_float(load_raw<std::uint16_t>(src + 2 * i, swap)));
      }
    }
    return;
  }
  if (dt.kind == Kind::kBool) {
    for (std::size_t i = 0; i < n; ++i) dst[i] = static_cast<T>(src[i] != 0 ? 1 : 0);
    return;
  }
  if (dt.kind == Kind::kInt) {
    switch (dt.size) {
      case 1:
        return convert_int<T, std::int8_t>(src, n, swap, dst, name);
      case 2:
        return convert_int<T, std::int16_t>(src, n, swap, dst, name);
      case 4:
        return convert_int<T, std::int32_t>(src, n, swap, dst, name);
      default:
        return convert_int<T, std::int64_t>(src, n, swap, dst, name);
    }
  }
  switch (dt.size) {
    case 1:
      return convert_int<T, std::uint8_t>(src, n, swap, dst, name);
    case 2:
      return convert_int<T, std::uint16_t>(src, n, swap, dst, name);
    case 4:
      return convert_int<T, std::uint32_t>(src, n, swap, dst, name);
    default:
      return convert_int<T, std::uint64_t>(src, n, swap, dst, name);
  }
}

// Fortran (column-major) storage -> C (row-major) order.
template <class T>
void fortran_to_c(const std::vector<std::size_t>& shape, std::vector<T>& data) {
  const std::size_t rank = shape.size();
  if (rank < 2 || data.empty()) return;
  std::vector<std::size_t> fstride(rank);
  fstride[0] = 1;
  for (std::size_t k = 1; k < rank; ++k) fstride[k] = fstride[k - 1] * shape[k - 1];
  std::vector<T> out(data.size());
  std::vector<std::size_t> idx(rank, 0);
  std::size_t src = 0;
  for (std::size_t dst = 0; dst < out.size(); ++dst) {
    out[dst] = data[src];
    for (std::size_t k = rank; k-- > 0;) {  // odometer over the C-order index
      if (++idx[k] < shape[k]) {
        src += fstride[k];
        break;
      }
      src -= fstride[k] * (shape[k] - 1);
      idx[k] = 0;
    }
  }
  data.swap(out);
}

template <class T>
DType dtype_of() {
  DType d;
  d.big_endian = false;
  if constexpr (std::is_same_v<T, float>) {
    d.kind = Kind::kFloat, d.size = 4;
  } else if constexpr (std::is_same_v<T, double>) {
    d.kind = Kind::kFloat, d.size = 8;
  } else if constexpr (std::is_same_v<T, bool>) {
    d.kind = Kind::kBool, d.size = 1;
  } else if constexpr (std::is_same_v<T, std::uint8_t>) {
    d.kind = Kind::kUInt, d.size = 1;
  } else if constexpr (std::is_same_v<T, std::int32_t>) {
    d.kind = Kind::kInt, d.size = 4;
  } else {
    static_assert(std::is_same_v<T, std::int64_t>, "unsupported element type");
    d.kind = Kind::kInt, d.size = 8;
  }
  return d;
}

}  // namespace

Header parse_header_prefix(const char* bytes, std::size_t avail, std::size_t size,
                           const std::string& name);

template <class T>
void convert_elements(const DType& dt, const char* src, std::size_t n, T* dst,
                      const std::string& name) {
  convert(dt, src, n, dst, name);
}

template <class T>
void fortran_order_to_c(const std::vector<std::size_t>& shape, std::vector<T>& data) {
  fortran_to_c(shape, data);
}

std::string DType::str() const {
  const char order = size == 1 ? '|' : (big_endian ? '>' : '<');
  const char k = kind == Kind::kFloat  ? 'f'
                 : kind == Kind::kInt  ? 'i'
                 : kind == Kind::kUInt ? 'u'
                                       : 'b';
  return std::string(1, order) + k + std::to_string(size);
}

std::string DType::name() const {
  switch (kind) {
    case Kind::kFloat:
      return "float" + std::to_string(size * 8);
    case Kind::kInt:
      return "int" + std::to_string(size * 8);
    case Kind::kUInt:
      return "uint" + std::to_string(size * 8);
    default:
      return "bool";
  }
}

std::size_t Header::count() const {
  std::size_t n = 1;
  for (std::size_t d : shape) n *= d;
  return n;
}

std::string shape_str(const std::vector<std::size_t>& shape) {
  std::string s = "(";
  for (std::size_t i = 0; i < shape.size(); ++i) {
    if (i) s += ", ";
    s += std::to_string(shape[i]);
  }
  if (shape.size() == 1) s += ",";
  return s + ")";
}

Header parse_header(const char* bytes, std::size_t size, const std::string& name) {
  return parse_header_prefix(bytes, size, size, name);
}

Header parse_header_prefix(const char* bytes, std::size_t avail, std::size_t size,
                           const std::string& name) {
  // `avail` bytes are in memory, the file has `size`; the header must lie within the first `avail`.
  if (avail < size && avail < kMagicLen + 12) size = avail;
  if (size < kMagicLen || std::memcmp(bytes, kMagic, kMagicLen) != 0) {
    if (size >= 2 && bytes[0] == 'P' && bytes[1] == 'K')
      fail(name, "bad magic: this is a zip archive (.npz?), not a .npy file");
    if (size >= 1 && static_cast<unsigned char>(bytes[0]) == 0x80)
      fail(name,
           "bad magic: this is a Python pickle, not a .npy file; save the array with np.save");
    if (size == 0) fail(name, "empty file (0 bytes), not a .npy file");
    if (size < kMagicLen && std::memcmp(bytes, kMagic, size) == 0)
      fail(name, "truncated header: file ends after " + std::to_string(size) + " bytes");
    fail(name, "bad magic: not a .npy file (it does not start with \\x93NUMPY)");
  }
  Header h;
  if (size < kMagicLen + 2) fail(name, "truncated header: file ends before the format version");
  h.major = static_cast<unsigned char>(bytes[6]);
  h.minor = static_cast<unsigned char>(bytes[7]);
  if (!((h.major == 1 || h.major == 2 || h.major == 3) && h.minor == 0))
    fail(name, "unsupported .npy format version " + std::to_string(h.major) + "." +
                   std::to_string(h.minor) + " (1.0, 2.0 and 3.0 are known)");
  const int len_bytes = h.major == 1 ? 2 : 4;
  const std::size_t preamble = kMagicLen + 2 + static_cast<std::size_t>(len_bytes);
  if (size < preamble) fail(name, "truncated header: file ends inside the header length");
  const std::size_t header_len = read_le(bytes + kMagicLen + 2, len_bytes);
  if (header_len > kMaxHeaderLen)
    fail(name, "header length " + std::to_string(header_len) + " bytes is not plausible");
  if (header_len > size - preamble)
    fail(name, "truncated header: header length is " + std::to_string(header_len) +
                   " bytes but the file has " + std::to_string(size - preamble) +
                   " after the preamble");
  if (header_len > avail - preamble) fail(name, "header could not be read completely");
  const std::string text(bytes + preamble, header_len);
  HeaderParser(text, name).parse(h);
  h.data_offset = preamble + header_len;

  std::size_t count = 1;
  for (std::size_t d : h.shape) {
    if (d != 0 && count > std::numeric_limits<std::size_t>::max() / d)
      fail(name, "shape " + shape_str(h.shape) + " disagrees with the file size (" +
                     std::to_string(size) + " bytes): its element count overflows");
    count *= d;
  }
  const std::size_t item = static_cast<std::size_t>(h.dtype.size);
  const std::size_t have = size - h.data_offset;
  if (count > have / item + 1) {  // cheap pre-check that also prevents overflow below
    const std::size_t most = std::numeric_limits<std::size_t>::max();
    fail(name, "truncated data: shape " + shape_str(h.shape) + " " + h.dtype.name() + " needs " +
                   (count <= most / item ? std::to_string(count * item)
                                         : "more than " + std::to_string(most)) +
                   " bytes, the file has " + std::to_string(have));
  }
  const std::size_t need = count * item;
  if (need > have)
    fail(name, "truncated data: shape " + shape_str(h.shape) + " " + h.dtype.name() + " needs " +
                   std::to_string(need) + " bytes, the file has " + std::to_string(have));
  if (need < have)
    fail(name, "shape " + shape_str(h.shape) + " " + h.dtype.name() +
                   " disagrees with the file size: " + std::to_string(have - need) +
                   " bytes follow the array data");
  return h;
}

template <class T>
void decode(const char* bytes, std::size_t size, const std::string& name, Array<T>& out) {
  const Header h = parse_header(bytes, size, name);
  const std::size_t n = h.count();
  out.shape = h.shape;
  out.data.resize(n);
  convert<T>(h.dtype, bytes + h.data_offset, n, out.data.data(), name);
  if (h.fortran_order) fortran_to_c(out.shape, out.data);
}

template <class T>
void load(const std::string& path, Array<T>& out, std::vector<char>& scratch) {
  files::read_all(path, scratch);
  decode(scratch.data(), scratch.size(), path, out);
}

template <class T>
Array<T> load(const std::string& path) {
  Array<T> a;
  std::vector<char> scratch;
  load(path, a, scratch);
  return a;
}

Header load_header(const std::string& path) {
  // The header is small: read a prefix, parse it, and check its sizes against the real file size.
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    std::vector<char> probe;  // read_all() words the precise reason (missing, folder, permission)
    files::read_all(path, probe);
    fail(path, "cannot be opened");
  }
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    fail(path, "not a regular file");
  }
  const std::size_t file_size = static_cast<std::size_t>(st.st_size);
  // Read the preamble first, then as much as its header length asks for (bounded by the file's size
  // and by the largest header we accept; parse_header_prefix reports what does not fit).
  std::vector<char> buf(std::min<std::size_t>(file_size, kMagicLen + 6));
  std::size_t got = 0;
  auto fill = [&] {
    while (got < buf.size()) {
      const ssize_t r = ::read(fd, buf.data() + got, buf.size() - got);
      if (r <= 0) break;
      got += static_cast<std::size_t>(r);
    }
  };
  fill();
  if (got == buf.size() && got >= kMagicLen + 4) {
    const int major = static_cast<unsigned char>(buf[6]);
    const int len_bytes = major == 1 ? 2 : 4;
    const std::size_t want =
        kMagicLen + 2 + static_cast<std::size_t>(len_bytes) +
        std::min<std::size_t>(read_le(buf.data() + kMagicLen + 2, len_bytes), kMaxHeaderLen);
    buf.resize(std::min(file_size, std::max(want, buf.size())));
    fill();
  }
  ::close(fd);
  return parse_header_prefix(buf.data(), got, file_size, path);
}

template <class T>
void encode(const std::vector<std::size_t>& shape, const T* data, std::string& out) {
  std::size_t n = 1;
  for (std::size_t d : shape) n *= d;
  std::string dict = "{'descr': '" + dtype_of<T>().str() +
                     "', 'fortran_order': False, 'shape': " + shape_str(shape) + ", }";
  std::size_t preamble = kMagicLen + 2 + 2;
  int major = 1;
  // Version 1.0 unless its 2-byte length cannot hold the padded header.
  const std::size_t total_v1 = preamble + dict.size() + 1;
  if (total_v1 + (64 - total_v1 % 64) % 64 - preamble > 65535) {
    major = 2;
    preamble = kMagicLen + 2 + 4;
  }
  const std::size_t total = preamble + dict.size() + 1;
  dict.append((64 - total % 64) % 64, ' ');
  dict += '\n';
  const std::size_t hlen = dict.size();
  out.clear();
  out.reserve(preamble + hlen + n * sizeof(T));
  out.append(kMagic, kMagicLen);
  out += static_cast<char>(major);
  out += '\0';
  out += static_cast<char>(hlen & 0xFF);
  out += static_cast<char>((hlen >> 8) & 0xFF);
  if (major == 2) {
    out += static_cast<char>((hlen >> 16) & 0xFF);
    out += static_cast<char>((hlen >> 24) & 0xFF);
  }
  out += dict;
  if constexpr (std::is_same_v<T, bool>) {
    for (std::size_t i = 0; i < n; ++i) out += static_cast<char>(data[i] ? 1 : 0);
  } else {
    out.append(reinterpret_cast<const char*>(data), n * sizeof(T));  // host is little-endian
  }
}

template <class T>
void save(const std::string& path, const std::vector<std::size_t>& shape, const T* data) {
  thread_local std::string buf;
  encode(shape, data, buf);
  files::write_atomic(path, buf);
}

#define H3D_NPY_INSTANTIATE_READ(T)                                                      \
  template void convert_elements<T>(const DType&, const char*, std::size_t, T*,          \
                                    const std::string&);                                 \
  template void fortran_order_to_c<T>(const std::vector<std::size_t>&, std::vector<T>&); \
  template void decode<T>(const char*, std::size_t, const std::string&, Array<T>&);      \
  template void load<T>(const std::string&, Array<T>&, std::vector<char>&);              \
  template Array<T> load<T>(const std::string&);
#define H3D_NPY_INSTANTIATE_WRITE(T)                                                \
  template void encode<T>(const std::vector<std::size_t>&, const T*, std::string&); \
  template void save<T>(const std::string&, const std::vector<std::size_t>&, const T*);

H3D_NPY_INSTANTIATE_READ(float)
H3D_NPY_INSTANTIATE_READ(double)
H3D_NPY_INSTANTIATE_READ(std::int64_t)
H3D_NPY_INSTANTIATE_READ(std::int32_t)
H3D_NPY_INSTANTIATE_READ(std::uint8_t)
H3D_NPY_INSTANTIATE_WRITE(float)
H3D_NPY_INSTANTIATE_WRITE(double)
H3D_NPY_INSTANTIATE_WRITE(std::int64_t)
H3D_NPY_INSTANTIATE_WRITE(std::int32_t)
H3D_NPY_INSTANTIATE_WRITE(std::uint8_t)
H3D_NPY_INSTANTIATE_WRITE(bool)

}  // namespace h3d::npy
