#pragma once
// Conversion of arguments between numpy and the libraries: what every binding of the module shares.
// Arrays in: any float dtype (float16/32/64), any strides or byte order; float32 / float64 in the
// machine's byte order are described where they lie (Strided) and read from there, the others
// converted by numpy first. Arrays out: float32, as the h3d commands write.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <type_traits>
#include <vector>

#include "formats/npy.hpp"

namespace h3d::python {

namespace py = pybind11;

/// Float values held by numpy in any strides: float32 or float64 in the machine's byte order.
struct Strided {
  const char* base = nullptr;
  int itemsize = 8;
  std::vector<py::ssize_t> shape, strides;  ///< bytes
  std::size_t size() const {
    std::size_t n = 1;
    for (py::ssize_t d : shape) n *= static_cast<std::size_t>(d);
    return n;
  }
  /// Float64 in C order, aligned: its data can be read in place.
  bool is_c_double() const { return itemsize == 8 && is_c_order() && aligned(); }
  /// Float32 in C order, aligned.
  bool is_c_float() const { return itemsize == 4 && is_c_order() && aligned(); }
  /// The values at multiples of their size (numpy's unaligned arrays, e.g. np.frombuffer at an
  /// odd offset, are not: they are read by copy).
  bool aligned() const {
    return reinterpret_cast<std::uintptr_t>(base) % static_cast<std::uintptr_t>(itemsize) == 0;
  }
  bool is_c_order() const {
    py::ssize_t want = itemsize;
    for (std::size_t k = shape.size(); k-- > 0;) {
      if (shape[k] != 1 && strides[k] != want) return false;
      want *= shape[k];
    }
    return true;
  }
  /// The sub-array of index i along the first dimension, its first `frames` rows.
  Strided row(py::ssize_t i, py::ssize_t frames) const {
    Strided r;
    r.base = base + i * strides[0];
    r.itemsize = itemsize;
    r.shape.assign(shape.begin() + 1, shape.end());
    r.strides.assign(strides.begin() + 1, strides.end());
    r.shape[0] = frames;
    return r;
  }
};

/// Copies the values of `src` to `out` in C order, as double. No Python calls (runs without the
/// GIL while the array is kept alive).
inline void read_strided(const Strided& src, double* out) {
  if (src.size() == 0) return;
  // Trailing dimensions that are contiguous are merged, so that a C-order array is one run.
  std::vector<py::ssize_t> shp = src.shape, str = src.strides;
  while (shp.size() >= 2 && str[str.size() - 2] == str.back() * shp.back()) {
    shp[shp.size() - 2] *= shp.back();
    str[str.size() - 2] = str.back();
    shp.pop_back();
    str.pop_back();
  }
  const int nd = static_cast<int>(shp.size());
  std::vector<py::ssize_t> idx(static_cast<std::size_t>(nd), 0);
  const py::ssize_t inner = nd ? shp.back() : 1, step = nd ? str.back() : 0;
  double* o = out;
  for (;;) {
    const char* p = src.base;
    for (int k = 0; k + 1 < nd; ++k)
      p += idx[static_cast<std::size_t>(k)] * str[static_cast<std::size_t>(k)];
    if (src.itemsize == 4) {
      if (step == 4 && reinterpret_cast<std::uintptr_t>(p) % alignof(float) == 0) {
        const float* f = reinterpret_cast<const float*>(p);
        for (py::ssize_t i = 0; i < inner; ++i) o[i] = f[i];
      } else {
        for (py::ssize_t i = 0; i < inner; ++i) {
          float f;
          std::memcpy(&f, p + i * step, 4);
          o[i] = f;
        }
      }
    } else if (step == 8) {
      std::memcpy(o, p, static_cast<std::size_t>(inner) * 8);
    } else {
      for (py::ssize_t i = 0; i < inner; ++i) std::memcpy(o + i, p + i * step, 8);
    }
    o += inner;
    int k = nd - 2;
    for (; k >= 0; --k) {
      if (++idx[static_cast<std::size_t>(k)] < shp[static_cast<std::size_t>(k)]) break;
      idx[static_cast<std::size_t>(k)] = 0;
    }
    if (k < 0) break;
  }
}

/// A numpy array (or what numpy.asarray makes an array) of real floats. float32 / float64 in the
/// machine's byte order are described in place (*keep holds the array); float16 and other byte
/// orders are converted by numpy to a float64 copy held by *keep.
/// @throws py::type_error for anything but a real floating-point array.
inline Strided strided_floats(const py::handle& obj, const std::string& what, py::object* keep) {
  if (obj.is_none()) throw py::type_error(what + ": expected a numpy array, got None");
  py::array a = py::array::ensure(obj);
  if (!a) {
    PyErr_Clear();
    throw py::type_error(what + ": expected a numpy array, got " +
                         std::string(py::str(py::type::of(obj).attr("__name__"))));
  }
  const py::dtype dt = a.dtype();
  if (dt.kind() != 'f' || dt.itemsize() > 8)
    throw py::type_error(what + ": expected float32 or float64 values, got " +
                         std::string(py::str(static_cast<const py::handle&>(dt))));
  const bool native = dt.byteorder() == '=' || dt.byteorder() == '<' || dt.byteorder() == '|';
  if (!native || (dt.itemsize() != 4 && dt.itemsize() != 8)) {
    a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(a);
    if (!a) throw py::error_already_set();
  }
  Strided s;
  s.base = static_cast<const char*>(a.data());
  s.itemsize = static_cast<int>(a.itemsize());
  s.shape.assign(a.shape(), a.shape() + a.ndim());
  s.strides.assign(a.strides(), a.strides() + a.ndim());
  *keep = std::move(a);
  return s;
}

/// The values of a float array as an npy::Array<double> in C order, written into `out` (whose
/// storage is reused). @throws py::type_error for anything but a real floating-point array.
inline void to_double_into(const py::handle& obj, const std::string& what, npy::Array<double>& out) {
  py::object keep;
  const Strided s = strided_floats(obj, what, &keep);
  out.shape.assign(s.shape.begin(), s.shape.end());
  out.data.resize(s.size());
  read_strided(s, out.data.data());
}

/// to_double_into() a new array.
inline npy::Array<double> to_double(const py::handle& obj, const std::string& what) {
  npy::Array<double> out;
  to_double_into(obj, what, out);
  return out;
}

/// A float32 numpy array of `shape` holding `data` (converted).
template <class T>
py::array_t<float> to_float32(const std::vector<std::size_t>& shape, const T* data) {
  std::vector<py::ssize_t> s(shape.begin(), shape.end());
  py::array_t<float> a(s);
  float* p = a.mutable_data();
  const std::size_t n = static_cast<std::size_t>(a.size());
  if constexpr (std::is_same_v<T, float>)
    std::memcpy(p, data, n * sizeof(float));
  else
    for (std::size_t i = 0; i < n; ++i) p[i] = static_cast<float>(data[i]);
  return a;
}

/// True when `obj` is a batch given as a list or tuple of clips.
inline bool is_clip_list(const py::handle& obj) {
  return py::isinstance<py::list>(obj) || py::isinstance<py::tuple>(obj);
}

}  // namespace h3d::python
