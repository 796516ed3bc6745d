#pragma once
// The parts of the h3dkit module, each binding one stage's library functions.

#include <pybind11/pybind11.h>

#include <stdexcept>

namespace h3d::python {

/// A file that cannot be read or is damaged: raised as OSError (other h3d::Error: ValueError).
struct OsError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// decode, encode, mirror, smooth, read_npy, Corpus.
void bind_convert(pybind11::module_& m);
/// limb_spec, fk, map, npr, export (where the mapper is built).
void bind_map(pybind11::module_& m);

}  // namespace h3d::python
