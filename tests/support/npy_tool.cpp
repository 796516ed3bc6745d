// Test tool: `h3d_npy_tool IN OUT TYPE` reads IN with h3d's reader (converting to TYPE) and writes
// OUT with h3d's writer; `h3d_npy_tool --header IN` prints the parsed header. Exit 1 with the error
// message on bad input; `h3d_npy_tool --png IN OUT` writes a uint8 (H,W,3) array as a PNG
// (png::encode_rgb). Used by the numpy and PNG interop tests.

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>

#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"
#include "formats/npz.hpp"
#include "formats/png.hpp"

namespace {
template <class T>
void roundtrip(const std::string& in, const std::string& out) {
  const h3d::npy::Array<T> a = h3d::npy::load<T>(in);
  h3d::npy::save(out, a);
}
}  // namespace

int main(int argc, char** argv) {
  try {
    if (argc == 3 && std::strcmp(argv[1], "--header") == 0) {
      const h3d::npy::Header h = h3d::npy::load_header(argv[2]);
      std::printf("%d.%d %s %s %s\n", h.major, h.minor, h.dtype.str().c_str(),
                  h.fortran_order ? "F" : "C", h3d::npy::shape_str(h.shape).c_str());
      return 0;
    }
    if (argc == 4 && std::strcmp(argv[1], "--png") == 0) {
      const h3d::npy::Array<std::uint8_t> a = h3d::npy::load<std::uint8_t>(argv[2]);
      if (a.shape.size() != 3 || a.shape[2] != 3)
        throw h3d::Error(argv[2], "expected a (H,W,3) array, got " + h3d::npy::shape_str(a.shape));
      h3d::files::write_atomic(argv[3],
                               h3d::png::encode_rgb(a.data.data(), static_cast<int>(a.shape[1]),
                                                    static_cast<int>(a.shape[0])));
      return 0;
    }
    if (argc == 4 &&
        std::strcmp(argv[1], "--npz") == 0) {  // every entry as float64 (int64 for ints)
      const h3d::npz::Archive a = h3d::npz::Archive::load(argv[2]);
      h3d::npz::Writer w;
      for (const std::string& n : a.names()) {
        try {
          const auto f = a.get<double>(n);
          w.add(n, f.shape, f.data.data());
        } catch (const h3d::Error&) {
          const auto i = a.get<std::int64_t>(n);
          w.add(n, i.shape, i.data.data());
        }
      }
      w.save(argv[3]);
      return 0;
    }
    if (argc != 4) {
      std::fprintf(stderr,
                   "usage: h3d_npy_tool IN OUT float32|float64|int64|int32|uint8 | --header IN\n");
      return 2;
    }
    const std::string type = argv[3];
    if (type == "float32")
      roundtrip<float>(argv[1], argv[2]);
    else if (type == "float64")
      roundtrip<double>(argv[1], argv[2]);
    else if (type == "int64")
      roundtrip<std::int64_t>(argv[1], argv[2]);
    else if (type == "int32")
      roundtrip<std::int32_t>(argv[1], argv[2]);
    else if (type == "uint8")
      roundtrip<std::uint8_t>(argv[1], argv[2]);
    else {
      std::fprintf(stderr, "unknown type %s\n", type.c_str());
      return 2;
    }
    return 0;
  } catch (const h3d::Error& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 1;
  }
}
