#include "python/src/clips.hpp"

#include <algorithm>
#include <cstring>

#include "converters/skeleton.hpp"
#include "formats/batch.hpp"
#include "formats/error.hpp"
#include "python/src/arrays.hpp"

namespace h3d::python {

namespace {

bool is_feature_width(std::size_t d) { return converters::joints_for_dim(d) != 0; }
bool is_joints_clip(const std::vector<std::size_t>& s) {
  return (s.size() == 3 && s[2] == 3 && s[1] >= 2) || (s.size() == 2 && s[1] == 66);
}
bool is_spec_clip(const std::vector<std::size_t>& s) {
  return (s.size() == 3 && s[1] == 4 && s[2] == 7) || (s.size() == 2 && s[1] == 28);
}
std::vector<std::size_t> tail(const std::vector<std::size_t>& s) { return {s.begin() + 1, s.end()}; }

}  // namespace

Layout features_layout(const std::vector<std::size_t>& s) {
  if (s.size() == 2 && is_feature_width(s[1])) return Layout::kClip;
  if (s.size() == 3 && is_feature_width(s[2])) return Layout::kBatch;
  return Layout::kInvalid;
}

Layout joints_layout(const std::vector<std::size_t>& s) {
  if (is_joints_clip(s)) return Layout::kClip;
  if (s.size() == 4 && is_joints_clip(tail(s))) return Layout::kBatch;
  return Layout::kInvalid;
}

Layout motion_layout(const std::vector<std::size_t>& s) {
  const Layout f = features_layout(s);
  return f != Layout::kInvalid ? f : joints_layout(s);
}

Layout map_input_layout(const std::vector<std::size_t>& s) {
  const Layout m = motion_layout(s);
  if (m != Layout::kInvalid) return m;
  if (is_spec_clip(s)) return Layout::kClip;
  if (s.size() == 4 && is_spec_clip(tail(s))) return Layout::kBatch;
  return Layout::kInvalid;
}

Layout angles_layout(const std::vector<std::size_t>& s) {
  if (s.size() == 2) return Layout::kClip;
  if (s.size() == 3) return Layout::kBatch;
  return Layout::kInvalid;
}

npy::Array<double>& spare_input() {
  static thread_local npy::Array<double> spare;
  return spare;
}

namespace {

// A clip of a call: in place (a view) where allowed and possible, else read by run_clips().
void set_source(Clip& c, const Strided& s, bool allow_view) {
  c.in.shape.assign(s.shape.begin(), s.shape.end());
  if (allow_view && s.is_c_double())
    c.view = reinterpret_cast<const double*>(s.base);
  else if (allow_view && s.is_c_float())
    c.view32 = reinterpret_cast<const float*>(s.base);
  else
    c.src = s;
}

}  // namespace

ClipBatch read_clips(const py::handle& obj, const py::object& lengths, LayoutOf layout,
                     const std::string& expected, const std::string& what, bool allow_view) {
  ClipBatch b;
  if (is_clip_list(obj)) {
    if (!lengths.is_none())
      throw py::value_error(what + ": lengths= applies to an (N, T, ...) array, not to a list");
    b.form = ClipBatch::Form::kList;
    std::size_t i = 0;
    for (const py::handle item : obj) {
      const std::string name = what + "[" + std::to_string(i++) + "]";
      b.keep.emplace_back();
      const Strided s = strided_floats(item, name, &b.keep.back());
      const std::vector<std::size_t> shape(s.shape.begin(), s.shape.end());
      if (layout(shape) != Layout::kClip)
        throw py::value_error(name + ": expected " + expected + ", got shape " +
                              npy::shape_str(shape));
      b.clips.emplace_back();
      set_source(b.clips.back(), s, allow_view);
    }
    return b;
  }
  b.keep.emplace_back();
  const Strided s = strided_floats(obj, what, &b.keep.back());
  const std::vector<std::size_t> shape(s.shape.begin(), s.shape.end());
  const Layout l = layout(shape);
  if (l == Layout::kInvalid)
    throw py::value_error(what + ": expected " + expected + " (or a batch of them), got shape " +
                          npy::shape_str(shape));
  if (l == Layout::kClip) {
    if (!lengths.is_none())
      throw py::value_error(what + ": lengths= applies to an (N, T, ...) batch, got one clip " +
                            npy::shape_str(shape));
    b.clips.emplace_back();
    Clip& c = b.clips.back();
    if (allow_view && (s.is_c_double() || s.is_c_float())) {
      set_source(c, s, true);
    } else {
      // Read now, into the thread's spare storage (given back by ~ClipBatch).
      std::swap(c.in, spare_input());
      c.in.shape = shape;
      c.in.data.resize(s.size());
      read_strided(s, c.in.data.data());
    }
    return b;
  }
  b.form = ClipBatch::Form::kPadded;
  const std::size_t N = shape[0], T = shape[1];
  if (N == 0)  // its results' shape would be unknown: give a list (an empty one gives [])
    throw py::value_error(what + ": an empty batch " + npy::shape_str(shape));
  b.padded_frames = T;
  std::vector<std::size_t> len(N, T);
  if (!lengths.is_none()) {
    auto arr = py::array_t<double>::ensure(lengths);
    if (!arr) {
      PyErr_Clear();
      throw py::type_error("lengths: expected a sequence of frame counts");
    }
    const npy::Array<double> given = to_double(arr, "lengths");
    if (given.rank() != 1 || given.size() != N)
      throw py::value_error("lengths: expected " + std::to_string(N) +
                            " lengths (one per clip), got shape " + npy::shape_str(given.shape));
    for (std::size_t i = 0; i < N; ++i) {
      const double v = given.data[i];
      if (!(v >= 1 && v <= static_cast<double>(T)) ||
          v != static_cast<double>(static_cast<std::size_t>(v)))
        throw py::value_error("lengths[" + std::to_string(i) + "] = " +
                              py::str(py::float_(v)).cast<std::string>() +
                              ": expected a whole number of frames in [1, " + std::to_string(T) +
                              "]");
      len[i] = static_cast<std::size_t>(v);
    }
  }
  b.clips.resize(N);
  for (std::size_t i = 0; i < N; ++i)
    set_source(b.clips[i], s.row(static_cast<py::ssize_t>(i), static_cast<py::ssize_t>(len[i])),
               allow_view);
  return b;
}

void run_clips(ClipBatch& batch, int threads, const std::function<void(Clip&, int)>& fn) {
  auto one = [&](std::size_t i, int w) {
    Clip& c = batch.clips[i];
    try {
      if (c.src.base) {
        c.in.data.resize(c.src.size());
        read_strided(c.src, c.in.data.data());
      }
      fn(c, w);
    } catch (const Error& e) {
      c.error = e.what();
    } catch (const std::exception& e) {
      c.error = std::string("internal error: ") + e.what();
    }
  };
  py::gil_scoped_release nogil;
  if (batch.clips.size() == 1)
    one(0, 0);
  else
    batch::parallel_for(batch.clips.size(), std::min<int>(batch::thread_count(threads),
                                                          static_cast<int>(batch.clips.size())),
                        one);
}

void issue_warnings(const std::vector<std::string>& warnings, const std::string& label) {
  for (const std::string& w : warnings)
    if (PyErr_WarnEx(PyExc_UserWarning, (label + w).c_str(), 1) != 0)
      throw py::error_already_set();  // warnings turned into errors
}

std::string clip_label(const ClipBatch& batch, std::size_t i) {
  return batch.form == ClipBatch::Form::kOne ? std::string() : "clip " + std::to_string(i) + ": ";
}

namespace {

// A float32 array of `shape` that owns `data` (moved, no copy).
py::array owning_float32(const std::vector<std::size_t>& shape, std::vector<float>&& data) {
  auto* held = new std::vector<float>(std::move(data));
  py::capsule owner(held, [](void* p) { delete static_cast<std::vector<float>*>(p); });
  const std::vector<py::ssize_t> s(shape.begin(), shape.end());
  return py::array_t<float>(s, held->data(), owner);
}

}  // namespace

py::object results(ClipBatch& batch, long frames_delta) {
  for (std::size_t i = 0; i < batch.clips.size(); ++i)
    if (!batch.clips[i].error.empty()) throw py::value_error(clip_label(batch, i) + batch.clips[i].error);
  for (std::size_t i = 0; i < batch.clips.size(); ++i)
    issue_warnings(batch.clips[i].warnings, clip_label(batch, i));
  if (batch.form == ClipBatch::Form::kOne)
    return owning_float32(batch.clips[0].out_shape, std::move(batch.clips[0].out));
  if (batch.form == ClipBatch::Form::kList) {
    py::list l;
    for (Clip& c : batch.clips) l.append(owning_float32(c.out_shape, std::move(c.out)));
    return std::move(l);
  }
  // Padded: (N, T', rest...) with zeros past each clip's frames.
  const std::size_t N = batch.clips.size();
  const long Tl = static_cast<long>(batch.padded_frames) + frames_delta;
  const std::size_t T = Tl > 0 ? static_cast<std::size_t>(Tl) : 0;
  std::vector<py::ssize_t> shape{static_cast<py::ssize_t>(N), static_cast<py::ssize_t>(T)};
  std::size_t row = 1;
  if (N > 0)
    for (std::size_t k = 1; k < batch.clips[0].out_shape.size(); ++k) {
      shape.push_back(static_cast<py::ssize_t>(batch.clips[0].out_shape[k]));
      row *= batch.clips[0].out_shape[k];
    }
  py::array_t<float> a(shape);
  float* p = a.mutable_data();
  std::fill(p, p + a.size(), 0.0f);
  for (std::size_t i = 0; i < N; ++i) {
    const Clip& c = batch.clips[i];
    std::memcpy(p + i * T * row, c.out.data(), std::min(c.out.size(), T * row) * sizeof(float));
  }
  return std::move(a);
}

}  // namespace h3d::python
