// The h3dkit CPython module: h3dkit's libraries on numpy arrays (python/h3dkit.pyi documents the
// API). Nothing here but the conversion of arguments and errors; the work is the libraries'.

#include <dlfcn.h>
#include <pybind11/pybind11.h>

#include "formats/error.hpp"
#include "python/src/bindings.hpp"

namespace py = pybind11;

namespace {

// Modules loaded later (libh3d_ceres.so for method="ceres") take h3dkit's functions from the
// program that loaded them: make this library's symbols global, as the h3d program's are.
void export_symbols() {
  Dl_info info;
  if (dladdr(reinterpret_cast<void*>(&export_symbols), &info) && info.dli_fname)
    dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL);
}

}  // namespace

PYBIND11_MODULE(h3dkit, m) {
  m.doc() =
      "h3dkit's core on numpy arrays: HumanML3D features <-> joints, the limb specification, NAO "
      "mapping (network, NLopt, Ceres), mapping metrics and controller clips. See docs/python.md.";
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const h3d::python::OsError& e) {
      PyErr_SetString(PyExc_OSError, e.what());
    } catch (const h3d::Error& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    }
  });
  export_symbols();
  m.attr("__version__") = H3D_VERSION;
  h3d::python::bind_convert(m);
#ifdef H3D_PY_WITH_MAPPER
  h3d::python::bind_map(m);
  m.attr("has_mapper") = true;
#else
  m.attr("has_mapper") = false;
#endif
}
