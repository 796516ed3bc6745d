#pragma once
/// @file
/// @brief NumPy `.npy` files: reading (format 1.0, 2.0, 3.0; any byte order, C or Fortran order,
/// any rank; float16/32/64, signed and unsigned integers, bool) and writing (standard 1.0, or 2.0
/// when the header needs it). Every size in a header is checked against the file before it is used.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace h3d::npy {

/// @brief Element type of a stored array.
enum class Kind { kFloat, kInt, kUInt, kBool };

/// @brief A numeric dtype as written in a header's `descr` ("<f4", ">i8", "|u1", "|b1").
struct DType {
  Kind kind = Kind::kFloat;
  int size = 4;             ///< bytes per element: 1, 2, 4 or 8
  bool big_endian = false;  ///< stored byte order (irrelevant for 1-byte types)

  /// @brief The descr string, e.g. "<f4".
  std::string str() const;
  /// @brief numpy's name, e.g. "float32".
  std::string name() const;
  bool operator==(const DType& o) const {
    return kind == o.kind && size == o.size && (size == 1 || big_endian == o.big_endian);
  }
};

/// @brief The parsed and validated header of a `.npy` file.
struct Header {
  int major = 1, minor = 0;  ///< format version
  DType dtype;
  bool fortran_order = false;
  std::vector<std::size_t> shape;
  std::size_t data_offset = 0;  ///< bytes from the start of the file to the first element

  /// @brief Number of elements (1 for a 0-d array).
  std::size_t count() const;
};

/// @brief A dense array in C (row-major) order.
template <class T>
struct Array {
  std::vector<std::size_t> shape;
  std::vector<T> data;

  std::size_t size() const { return data.size(); }
  std::size_t rank() const { return shape.size(); }
  std::size_t dim(std::size_t i) const { return shape.at(i); }
};

/// @brief "(170, 263)" — shapes in messages are written the way numpy prints them.
std::string shape_str(const std::vector<std::size_t>& shape);

/// @brief Parses and validates a header from the first `size` bytes of a file.
/// @param name file name used in error messages
/// @throws h3d::Error on bad magic, unsupported version, truncated or unparsable header,
/// unsupported or pickled dtype, or a shape that disagrees with `size` (the whole file's size).
Header parse_header(const char* bytes, std::size_t size, const std::string& name);

/// @brief Decodes a whole `.npy` image held in memory, converting elements to `T` in C order.
/// Supported T: float, double, std::int64_t, std::int32_t, std::uint8_t. Float data converts only
/// to float or double; integer and bool data convert to any T.
/// @throws h3d::Error naming `name` on any problem.
template <class T>
void decode(const char* bytes, std::size_t size, const std::string& name, Array<T>& out);

/// @brief Converts `n` elements of dtype `dt`, stored at `src` in its byte order, to T as
/// decode() does (same T and the same refusals, naming `name`).
template <class T>
void convert_elements(const DType& dt, const char* src, std::size_t n, T* dst,
                      const std::string& name);

/// @brief Reorders the elements of an array stored in Fortran (column-major) order into C order.
template <class T>
void fortran_order_to_c(const std::vector<std::size_t>& shape, std::vector<T>& data);

/// @brief Reads and decodes a file. `scratch` is reused between calls to avoid allocations.
/// @throws h3d::Error naming the file on any problem (missing, unreadable, damaged).
template <class T>
void load(const std::string& path, Array<T>& out, std::vector<char>& scratch);

/// @brief Convenience form of load().
template <class T>
Array<T> load(const std::string& path);

/// @brief Reads only the header of a file (at most the first few kilobytes), checking it against
/// the file's size. @throws h3d::Error naming the file.
Header load_header(const std::string& path);

/// @brief Encodes an array as the bytes of a `.npy` file (little-endian, C order, version 1.0,
/// or 2.0 when the header is longer than 65535 bytes), appended to `out` after clearing it.
/// Supported T: float, double, std::int64_t, std::int32_t, std::uint8_t, bool.
template <class T>
void encode(const std::vector<std::size_t>& shape, const T* data, std::string& out);

/// @brief Writes an array to `path` atomically (temporary file in the same folder, then rename), so
/// that no partial file is ever left under `path`. Parent folders are created.
/// @throws h3d::Error naming the file when it cannot be written.
template <class T>
void save(const std::string& path, const std::vector<std::size_t>& shape, const T* data);

template <class T>
void save(const std::string& path, const Array<T>& a) {
  save(path, a.shape, a.data.data());
}

}  // namespace h3d::npy
