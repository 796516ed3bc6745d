// h3dkit.decode, encode, mirror, smooth (converters::convert_clip, as h3d convert runs it),
// read_npy and Corpus (formats' reader).

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "converters/convert_job.hpp"
#include "converters/features.hpp"
#include "formats/batch.hpp"
#include "formats/corpus.hpp"
#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "python/src/arrays.hpp"
#include "python/src/bindings.hpp"
#include "python/src/clips.hpp"

namespace h3d::python {

namespace {

// The (mean, std) pair of denorm=.
std::optional<corpus::Normalization> normalization(const py::object& denorm) {
  if (denorm.is_none()) return std::nullopt;
  if (!is_clip_list(denorm) || py::len(denorm) != 2)
    throw py::type_error("denorm: expected a pair (mean, std) of 1-d arrays");
  const py::sequence pair = denorm;
  npy::Array<double> m = to_double(pair[0], "denorm mean"), s = to_double(pair[1], "denorm std");
  if (m.rank() != 1 || s.rank() != 1)
    throw py::value_error("denorm: expected 1-d arrays (D,), got " + npy::shape_str(m.shape) +
                          " and " + npy::shape_str(s.shape));
  try {
    return corpus::make_normalization(std::move(m.data), std::move(s.data), "denorm mean",
                                      "denorm std");
  } catch (const Error& e) {
    throw py::value_error(e.what());
  }
}

constexpr const char* kMotion = "(T, 263) features or (T, 22, 3) joints";

// Runs convert_clip() on every clip of a call (as h3d convert does). A single clip runs on the
// calling thread's own workspace, kept between calls, so that a loop over clips allocates only
// the array it returns: a plain decode of an array read in place writes into that array
// (converters::decode_clip), the others give it the clip's output buffer.
py::object convert(ClipBatch batch, const converters::ClipOptions& opt, int threads,
                   long frames_delta) {
  const bool single = batch.form == ClipBatch::Form::kOne;
  static thread_local converters::ClipWorkspace own_ws;
  if (single && (batch.clips[0].view || batch.clips[0].view32)) {
    // A plain decode of the caller's array goes straight into the array returned.
    const Clip& c = batch.clips[0];
    converters::ClipShape cs;
    try {
      cs = converters::classify(c.in.shape);
    } catch (const Error& e) {
      throw py::value_error(e.what());
    }
    if (converters::is_plain_decode(opt, cs) && cs.frames > 0) {
      const std::size_t T = opt.length > 0 && opt.length < cs.frames ? opt.length : cs.frames;
      py::array_t<float> r({static_cast<py::ssize_t>(T),
                            static_cast<py::ssize_t>(cs.joints), py::ssize_t{3}});
      float* dst = r.mutable_data();
      std::vector<std::string> warnings;
      std::string error;
      {
        py::gil_scoped_release nogil;
        try {
          warnings = c.view32 ? converters::decode_clip(opt, c.in.shape, c.view32, own_ws, dst)
                              : converters::decode_clip(opt, c.in.shape, c.view, own_ws, dst);
        } catch (const Error& e) {
          error = e.what();
        }
      }
      if (!error.empty()) throw py::value_error(error);
      issue_warnings(warnings, "");
      return std::move(r);
    }
  }
  static thread_local converters::ClipOutput own_out;
  const int n = single ? 0 : batch::thread_count(threads);
  std::vector<converters::ClipWorkspace> ws(static_cast<std::size_t>(n));
  std::vector<converters::ClipOutput> out(ws.size());
  run_clips(batch, threads, [&](Clip& c, int w) {
    const converters::ClipShape cs = converters::classify(c.in.shape);
    auto& cw = single ? own_ws : ws[static_cast<std::size_t>(w)];
    auto& co = single ? own_out : out[static_cast<std::size_t>(w)];
    if (!cs.features) {
      // convert_human_clip() takes the workspace's input (joints: a small copy).
      if (c.view || c.view32) {
        std::size_t count = 1;
        for (std::size_t d : c.in.shape) count *= d;
        cw.input.shape = c.in.shape;
        if (c.view)
          cw.input.data.assign(c.view, c.view + count);
        else
          cw.input.data.assign(c.view32, c.view32 + count);
      } else {
        std::swap(cw.input, c.in);
      }
      converters::convert_human_clip(opt, cw, co, "(T, 22, 3) joints");
    } else {
      if (c.view32)
        converters::convert_clip(opt, c.in.shape, c.view32, cw, co);
      else
        converters::convert_clip(opt, c.in.shape, c.data(), cw, co);
    }
    c.out_shape = co.shape;
    c.out.swap(co.data);
    c.warnings.swap(co.warnings);
  });
  return results(batch, frames_delta);
}

py::array read_npy(const std::string& path) {
  try {
    npy::Header h;
    {
      py::gil_scoped_release nogil;
      h = npy::load_header(path);
    }
    const std::vector<py::ssize_t> shape(h.shape.begin(), h.shape.end());
    auto make = [&](auto tag) -> py::array {
      using T = decltype(tag);
      npy::Array<T> a;
      {
        py::gil_scoped_release nogil;
        a = npy::load<T>(path);
      }
      py::array_t<T> r(shape);
      std::copy(a.data.begin(), a.data.end(), r.mutable_data());
      return std::move(r);
    };
    if (h.dtype.kind == npy::Kind::kFloat)
      return h.dtype.size <= 4 ? make(float{}) : make(double{});
    if (h.dtype.kind == npy::Kind::kBool) return make(std::uint8_t{}).attr("view")("bool");
    return make(std::int64_t{});
  } catch (const Error& e) {
    throw OsError(e.what());
  }
}

py::dict clip_dict(corpus::ClipData&& c) {
  py::dict d;
  d["id"] = c.id;
  d["features"] = c.has_features ? py::object(to_float32(c.features.shape, c.features.data.data()))
                                 : py::object(py::none());
  d["joints"] = c.has_joints ? py::object(to_float32(c.joints.shape, c.joints.data.data()))
                             : py::object(py::none());
  py::list caps;
  for (const corpus::Caption& k : c.captions) {
    py::dict cd;
    cd["text"] = k.text;
    py::list toks;
    for (const corpus::Token& t : k.tokens) toks.append(py::make_tuple(t.word, t.pos));
    cd["tokens"] = toks;
    cd["start"] = k.start;
    cd["end"] = k.end;
    caps.append(cd);
  }
  d["captions"] = caps;
  return d;
}

// h3dkit.Corpus: the clips of a HumanML3D root in a split.
class Corpus {
 public:
  Corpus(std::string root, std::string split) : root_(std::move(root)), split_(std::move(split)) {
    try {
      ids_ = corpus::clip_ids(root_, split_);
    } catch (const Error& e) {
      throw OsError(e.what());
    }
  }
  std::size_t size() const { return ids_.size(); }
  const std::vector<std::string>& ids() const { return ids_; }
  py::dict at(long i) const {
    const long n = static_cast<long>(ids_.size());
    if (i < 0) i += n;
    if (i < 0 || i >= n) throw py::index_error("clip index out of range");
    return get(ids_[static_cast<std::size_t>(i)]);
  }
  py::dict get(const std::string& id) const {
    corpus::ClipData c;
    try {
      py::gil_scoped_release nogil;
      c = corpus::load_clip(root_, id);
    } catch (const Error& e) {
      throw OsError(e.what());
    }
    return clip_dict(std::move(c));
  }
  py::dict check(int threads) const {
    corpus::CheckReport r;
    {
      py::gil_scoped_release nogil;
      r = corpus::check(root_, threads);
    }
    return py::module_::import("json").attr("loads")(r.to_json());
  }
  const std::string& root() const { return root_; }
  const std::string& split() const { return split_; }

 private:
  std::string root_, split_;
  std::vector<std::string> ids_;
};

}  // namespace

void bind_convert(py::module_& m) {
  m.def(
      "decode",
      [](const py::object& features, const py::object& denorm, const py::object& lengths,
         int threads) {
        converters::ClipOptions opt;
        opt.to = converters::Target::kJoints;
        opt.keep_joints = false;
        opt.denorm = normalization(denorm);
        return convert(read_clips(features, lengths, features_layout, "(T, 263) features", "features", true), opt, threads, 0);
      },
      py::arg("features"), py::arg("denorm") = py::none(), py::arg("lengths") = py::none(),
      py::arg("threads") = 0);
  m.def(
      "encode",
      [](const py::object& joints, const std::vector<std::string>& fix, const py::object& lengths,
         int threads) {
        converters::ClipOptions opt;
        opt.to = converters::Target::kFeatures;
        try {
          converters::apply_encode_fixes(fix, opt.encode);
        } catch (const Error& e) {
          throw py::value_error(e.what());
        }
        return convert(read_clips(joints, lengths, joints_layout, "(T, 22, 3) joints", "joints", true), opt, threads, -1);
      },
      py::arg("joints"), py::arg("fix") = std::vector<std::string>{},
      py::arg("lengths") = py::none(), py::arg("threads") = 0);
  m.def(
      "mirror",
      [](const py::object& motion, const py::object& lengths, int threads) {
        ClipBatch b = read_clips(motion, lengths, motion_layout, kMotion, "motion", true);
        // Joints stay joints; features become the mirrored clip's features (T-1 frames, as
        // h3d convert --mirror encodes them).
        converters::ClipOptions joints, features;
        joints.mirror = features.mirror = true;
        joints.to = converters::Target::kJoints;
        features.to = converters::Target::kFeatures;
        bool any_features = false, any_joints = false;
        for (const Clip& c : b.clips) {
          try {
            (converters::classify(c.in.shape).features ? any_features : any_joints) = true;
          } catch (const Error& e) {
            throw py::value_error(e.what());
          }
        }
        if (any_features && any_joints)
          throw py::value_error("motion: a batch of mirror() is all joints or all features");
        return convert(std::move(b), any_features ? features : joints, threads,
                       any_features ? -1 : 0);
      },
      py::arg("motion"), py::arg("lengths") = py::none(), py::arg("threads") = 0);
  m.def(
      "smooth",
      [](const py::object& motion, double sigma, const py::object& lengths, int threads) {
        if (!(sigma >= 0) || sigma > 1e6)
          throw py::value_error("sigma: expected a width in frames >= 0, got " +
                                std::string(py::str(py::float_(sigma))));
        converters::ClipOptions opt;
        opt.to = converters::Target::kJoints;
        opt.smooth_sigma = sigma;
        return convert(read_clips(motion, lengths, motion_layout, kMotion, "motion", true), opt, threads, 0);
      },
      py::arg("motion"), py::arg("sigma"), py::arg("lengths") = py::none(),
      py::arg("threads") = 0);
  m.def("read_npy", &read_npy, py::arg("path"));

  py::class_<Corpus>(m, "Corpus")
      .def(py::init<std::string, std::string>(), py::arg("root"), py::arg("split") = "all")
      .def("__len__", &Corpus::size)
      .def("__getitem__", &Corpus::at, py::arg("index"))
      .def("get", &Corpus::get, py::arg("id"))
      .def("check", &Corpus::check, py::arg("threads") = 0)
      .def_property_readonly("ids", &Corpus::ids)
      .def_property_readonly("root", &Corpus::root)
      .def_property_readonly("split", &Corpus::split)
      .def("__iter__",
           [](const py::object& self) {
             return py::module_::import("builtins").attr("map")(self.attr("get"),
                                                               self.attr("ids"));
           })
      .def("__repr__", [](const Corpus& c) {
        return "h3dkit.Corpus('" + c.root() + "', split='" + c.split() + "', " +
               std::to_string(c.size()) + " clips)";
      });
}

}  // namespace h3d::python
