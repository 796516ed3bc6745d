#pragma once
// Builds .npy images byte by byte, independently of h3d's writer, so that the reader can be fed
// headers numpy (or a damaged file) could hold: any descr, byte order, version, spacing and
// padding.

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace h3d::test {

/// The magic, version `major`.0, the header length (2 bytes for 1.0, else 4) and `dict`; when
/// `pad`, spaces and a newline pad the header so that the data starts at a multiple of 64, as numpy
/// does.
inline std::string npy_header(const std::string& dict, int major = 1, bool pad = true) {
  const std::size_t len_bytes = major == 1 ? 2 : 4;
  std::string text = dict;
  if (pad) {
    const std::size_t unpadded = 8 + len_bytes + text.size() + 1;
    text.append((64 - unpadded % 64) % 64, ' ');
    text += '\n';
  }
  std::string out("\x93NUMPY", 6);
  out += static_cast<char>(major);
  out += '\0';
  for (std::size_t i = 0; i < len_bytes; ++i)
    out += static_cast<char>((text.size() >> (8 * i)) & 0xFF);
  return out + text;
}

/// numpy's header dict for a descr, order and shape text such as "(2, 3)".
inline std::string npy_dict(const std::string& descr, bool fortran, const std::string& shape) {
  return "{'descr': '" + descr + "', 'fortran_order': " + (fortran ? "True" : "False") +
         ", 'shape': " + shape + ", }";
}

/// The bytes of `values` stored as U, in little- or big-endian order.
template <class U>
std::string raw_bytes(const std::vector<U>& values, bool big_endian) {
  std::string out;
  for (const U& v : values) {
    char b[sizeof(U)];
    std::memcpy(b, &v, sizeof(U));
    if (big_endian)
      for (std::size_t i = 0; i < sizeof(U) / 2; ++i) std::swap(b[i], b[sizeof(U) - 1 - i]);
    out.append(b, sizeof(U));
  }
  return out;
}

/// A whole .npy image: header (version `major`) followed by `data`.
inline std::string npy_image(const std::string& descr, bool fortran, const std::string& shape,
                             const std::string& data, int major = 1) {
  return npy_header(npy_dict(descr, fortran, shape), major) + data;
}

/// Writes `bytes` to `path` (replacing it), for tests that plant files.
inline void write_file(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!f) throw std::runtime_error("test setup: cannot write " + path);
}

}  // namespace h3d::test
