#pragma once
// Clips in and out of the module's batch functions: a single array, a list of arrays, or an
// (N, T, ...) array with lengths, each run through a library function on the library's threads
// with the GIL released.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "formats/npy.hpp"
#include "python/src/arrays.hpp"

namespace h3d::python {

namespace py = pybind11;

/// One clip of a call: its input (C-order double), its float32 output, the library's error.
struct Clip {
  npy::Array<double> in;        ///< in.shape always; in.data unless `view` is set
  const double* view = nullptr;  ///< read_clips(allow_view): the caller's float64 C-order data
  const float* view32 = nullptr; ///< read_clips(allow_view): the caller's float32 C-order data
  Strided src;                   ///< where in.data is read from by run_clips() (src.base set)
  const double* data() const { return view ? view : in.data.data(); }
  std::vector<std::size_t> out_shape;
  std::vector<float> out;
  std::string error;
  std::vector<std::string> warnings;  ///< the library's, issued as Python warnings
};

/// The calling thread's spare input storage: a single clip's input is read into it and it is
/// given back when the call ends, so that repeated calls on clips of one size neither allocate
/// nor clear memory.
npy::Array<double>& spare_input();

/// How a call's clips were given, to give the results back the same way.
struct ClipBatch {
  enum class Form { kOne, kList, kPadded } form = Form::kOne;
  std::vector<Clip> clips;
  std::size_t padded_frames = 0;  ///< kPadded: T of the input
  std::vector<py::object> keep;   ///< the arrays the clips' views and sources point into

  ClipBatch() = default;
  ClipBatch(ClipBatch&&) = default;
  ClipBatch& operator=(ClipBatch&&) = default;
  ~ClipBatch() {
    if (form == Form::kOne && clips.size() == 1 && !clips[0].view && !clips[0].view32)
      std::swap(clips[0].in, spare_input());
  }
};

/// What an array given to a call holds: one clip, a padded batch (N, T, ...) of clips, or neither.
enum class Layout { kClip, kBatch, kInvalid };
/// Tells the layout of an array by its shape.
using LayoutOf = Layout (*)(const std::vector<std::size_t>& shape);

/// (T, 263) features (any 12J-1 width) / (N, T, 263).
Layout features_layout(const std::vector<std::size_t>& shape);
/// (T, 22, 3) or (T, 66) joints / (N, T, 22, 3).
Layout joints_layout(const std::vector<std::size_t>& shape);
/// Features or joints, told apart by shape.
Layout motion_layout(const std::vector<std::size_t>& shape);
/// Features, joints, or (T, 4, 7) / (T, 28) limb specifications (h3d map's inputs).
Layout map_input_layout(const std::vector<std::size_t>& shape);
/// (T, dof) angles / (N, T, dof).
Layout angles_layout(const std::vector<std::size_t>& shape);

/// Reads the clips of a call: a list or tuple of clips, one clip, or a padded batch (N, T, ...)
/// whose clip i holds its first lengths[i] frames (all T without lengths).
/// @param expected the shapes the call takes, for the error ("expected ..., got shape ...")
/// @throws py::value_error / py::type_error for what cannot be clips.
/// @param allow_view clips that are float64 or float32, native and C-contiguous are not copied:
/// Clip::view / view32 point at their data (valid while the caller's array lives: the call).
ClipBatch read_clips(const py::handle& obj, const py::object& lengths, LayoutOf layout,
                     const std::string& expected, const std::string& what,
                     bool allow_view = false);

/// Runs fn(clip, worker) on every clip with the GIL released, on `threads` threads (0 = all
/// cores), after reading the clip's values from its source (in the worker); an h3d::Error goes
/// into clip.error.
void run_clips(ClipBatch& batch, int threads, const std::function<void(Clip&, int)>& fn);

/// Issues the library's warnings as UserWarning, each after `label` ("clip 3: " in a batch).
void issue_warnings(const std::vector<std::string>& warnings, const std::string& label);

/// The results, as given: one array, a list of arrays, or a zero-padded (N, T', ...) float32
/// array (T' = padded_frames + frames_delta, e.g. -1 for encode); the clips' warnings are issued
/// as UserWarning. @throws py::value_error naming the first clip that failed ("clip 3: ..." in a
/// batch). The arrays of single clips and lists take the clips' `out` buffers (no copy).
py::object results(ClipBatch& batch, long frames_delta = 0);

/// Names the clip in an error of a batch call.
std::string clip_label(const ClipBatch& batch, std::size_t i);

}  // namespace h3d::python
