#pragma once
/// @file
/// @brief `h3d convert`: one clip at a time (convert_clip) and whole corpora in parallel
/// (run_convert).

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "converters/features.hpp"
#include "formats/batch.hpp"
#include "formats/corpus.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"

namespace h3d::converters {

enum class Target { kJoints, kFeatures };

/// @brief What to do to each clip, in this order: denormalise (features only), cut to `length`
/// frames, decode (features -> joints), mirror, smooth, encode (when the target is features).
struct ClipOptions {
  Target to = Target::kJoints;
  std::optional<corpus::Normalization> denorm;  ///< applied to feature inputs
  std::size_t length = 0;                       ///< keep the first N input frames (0 = all)
  double smooth_sigma = 0;  ///< frames; Gaussian along time, mode nearest (0 = off)
  bool mirror = false;
  EncodeOptions encode;
  bool check_plausibility = true;  ///< warn about implausible decoded motion
  /// Leave the decoded joints (double) in ClipWorkspace::joints. Off, features decoded to joints
  /// with neither mirror nor smoothing go straight into ClipOutput::data as float32 (the same
  /// values, one pass less; the plausibility check reads those) and the workspace's joints are
  /// not set.
  bool keep_joints = true;
};

/// @brief Reusable per-thread storage.
struct ClipWorkspace {
  npy::Array<double> input;
  std::vector<double> joints, features, scratch;
  EncodeWorkspace enc;
  std::vector<char> file;
  files::HeldFile held;  ///< convert_file()'s
};

/// @brief A converted clip, ready to be written (float32).
struct ClipOutput {
  std::vector<std::size_t> shape;
  std::vector<float> data;
  std::vector<std::string> warnings;
  std::size_t frames() const { return shape.empty() ? 0 : shape[0]; }
};

/// @brief Kind of clip an array holds, told apart by shape: (T, 12J-1) features, (T, J, 3) or
/// (T, 66) joints; leading dimensions of size 1 are ignored.
struct ClipShape {
  bool features = false;
  std::size_t frames = 0, joints = 0;
};

/// @brief Classifies an array's shape. @throws h3d::Error ("expected (T, 263) features or (T, 22,
/// 3) joints, got ...") for anything else.
ClipShape classify(const std::vector<std::size_t>& shape);

/// @brief Reads the `.npy` file at `path` and converts it as convert_clip() does: mapped (large
/// files; files::HeldFile, no copy) or read into ws.held. A little-endian float32 C-order file
/// (HumanML3D's own) is converted from the file's bytes where they lie, without a copy into
/// ws.input (the same results: float32 values are read as the doubles they are). @throws
/// h3d::Error naming the file for a file that cannot be read or parsed or that shrank while it was
/// read, and as convert_clip() (without the file name) for its content.
void convert_file(const ClipOptions& opt, const std::string& path, ClipWorkspace& ws,
                  ClipOutput& out);

/// @brief Converts one clip held in `ws.input`. @throws h3d::Error (without a file name) on bad or
/// degenerate input: the caller names the file.
void convert_clip(const ClipOptions& opt, ClipWorkspace& ws, ClipOutput& out);

/// @brief convert_clip() of an array held elsewhere: `data` row-major of `shape` (ws.input is not
/// used), e.g. a caller's buffer converted without a copy.
void convert_clip(const ClipOptions& opt, const std::vector<std::size_t>& shape,
                  const double* data, ClipWorkspace& ws, ClipOutput& out);
/// @brief The same of float32 values (each read as the double it is exactly: the same results).
void convert_clip(const ClipOptions& opt, const std::vector<std::size_t>& shape,
                  const float* data, ClipWorkspace& ws, ClipOutput& out);

/// @brief The check every clip from outside passes: values[begin, end) finite, or h3d::Error
/// "contains NaN (first at frame F)" ("contains infinity ...") naming the first bad value's frame
/// (rows of `row` values from values[0]).
void check_finite(const double* values, std::size_t begin, std::size_t end, std::size_t row);
/// @brief check_finite() of float32 values.
void check_finite(const float* values, std::size_t begin, std::size_t end, std::size_t row);

/// @brief Whether convert_clip(opt) of a clip of this kind is a plain decode: features to joints,
/// neither mirror nor smoothing.
bool is_plain_decode(const ClipOptions& opt, const ClipShape& cs);
/// @brief convert_clip() of a plain decode into a caller's float32 buffer `out` of T x J x 3
/// values (T: the clip's frames, at most opt.length; J from classify(shape)), e.g. an array the
/// caller returns; opt.keep_joints is ignored (ws.joints is not set). @return the warnings.
/// @throws h3d::Error as convert_clip(), and when it is not a plain decode.
std::vector<std::string> decode_clip(const ClipOptions& opt, const std::vector<std::size_t>& shape,
                                     const double* data, ClipWorkspace& ws, float* out);
/// @brief decode_clip() of float32 values.
std::vector<std::string> decode_clip(const ClipOptions& opt, const std::vector<std::size_t>& shape,
                                     const float* data, ClipWorkspace& ws, float* out);

/// @brief The human clip a mapper stage takes (h3d map, report, pipeline; the Python module):
/// converts ws.input (already loaded) to HumanML3D joints in ws.joints (double, T x 66) and `out`
/// (float32) as convert_clip() does with opt.to = joints: (T, 263) features are decoded, (T, 22, 3)
/// or (T, 66) joints taken as they are (leading size-1 dimensions ignored; one (1, 22, 3) frame
/// handled). @return T.
/// @param expected what the caller takes, for the error on another shape ("expected ... got
/// shape").
/// @throws h3d::Error on another shape, another joint count, or what convert_clip() rejects.
std::size_t convert_human_clip(const ClipOptions& opt, ClipWorkspace& ws, ClipOutput& out,
                               const std::string& expected);

/// @brief A whole `h3d convert` run.
struct ConvertJob {
  ClipOptions clip;
  std::vector<std::string> inputs;
  std::string output;  ///< output folder
  int threads = 0;     ///< 0 = all cores
  bool quiet = false;
  bool skip_existing = false;
  bool sync = false;         ///< fsync each output before renaming it into place
  std::string shard;         ///< "K/N" or ""
  std::string summary_path;  ///< write the JSON summary here ("" = none)
  std::string command_line;  ///< recorded in the summary
};

/// @brief The files of a run (before sharding) and the corpus roots among its inputs.
struct ConvertPlan {
  std::vector<batch::Job> jobs;
  std::vector<std::string> roots;
};

/// @brief Plans the inputs into jobs (batch::plan with this command's corpus mapping and prefix).
/// @throws h3d::Error on missing inputs or colliding outputs (a usage error).
ConvertPlan plan_convert(const ConvertJob& job);

/// @brief Runs a conversion of a plan (sharded here when job.shard is set): every good file
/// converted, every bad one reported with its reason and no output, outputs written atomically, a
/// summary returned (and written to summary_path). @throws h3d::Error for a malformed shard.
batch::Summary run_convert(const ConvertJob& job, ConvertPlan plan);

/// @brief Plans and runs.
batch::Summary run_convert(const ConvertJob& job);

}  // namespace h3d::converters
