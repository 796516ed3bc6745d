#pragma once
/// @file
/// @brief `h3d import`: what Python text-to-motion generators write (MDM's `results.npy`,
/// normalised feature arrays, joint arrays, single or batched) -> a HumanML3D corpus root
/// (`new_joints/ID.npy` (T,22,3), `new_joint_vecs/ID.npy` (T-1,263) encoded as `h3d convert --to
/// features` does, `texts/ID.txt`, `all.txt`), one clip per sample and repetition.

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "converters/features.hpp"
#include "formats/batch.hpp"
#include "formats/corpus.hpp"

namespace h3d::converters {

/// @brief What an input file holds.
enum class ImportKind {
  kMdmResults,  ///< MDM's results.npy: a pickled dict (motion (N,22,3,T), text, lengths, ...)
  kFeatures,    ///< (T,263) or (N,T,263) features (normalised: give the Mean/Std pair)
  kJoints,      ///< (T,22,3), (T,66), (N,T,22,3) or (N,22,3,T) joint positions
};

const char* kind_name(ImportKind k);

/// @brief Per-clip options of an import.
struct ImportClipOptions {
  std::optional<corpus::Normalization> denorm;  ///< features only; joints with it fail
  /// Frames to keep per clip, for arrays (features, joints): empty = all, one value = every clip,
  /// else one per clip. MDM's results.npy carries its own (these are then ignored, with a warning).
  std::vector<std::size_t> lengths;
  /// Captions of inputs that have none (arrays; MDM entries with an empty text): one for every
  /// clip, or one per clip (per sample for MDM, shared by its repetitions).
  std::vector<std::string> texts;
  EncodeOptions encode;
  bool check_plausibility = true;  ///< warn about implausible decoded features
};

/// @brief The clips an input becomes, before anything is read beyond what naming them needs.
struct ImportProbe {
  ImportKind kind = ImportKind::kJoints;
  /// Id suffix of each clip in output order: "_sample00_rep00" (MDM, samples major), "_00"
  /// (batched arrays), "" (a single clip).
  std::vector<std::string> suffixes;
};

/// @brief One imported clip, ready to be written.
struct ImportedClip {
  std::string id;
  std::size_t frames = 0;       ///< T
  std::vector<float> joints;    ///< (T, 22, 3)
  std::vector<float> features;  ///< (T-1, 263): encode() of `joints` as stored (float32)
  std::string caption;          ///< one caption, cleaned (no '#', no line breaks)
};

/// @brief Everything an input becomes.
struct ImportedFile {
  ImportKind kind = ImportKind::kJoints;
  std::vector<ImportedClip> clips;
  std::vector<std::string> warnings;
};

/// @brief Parses `--lengths`: a comma list ("120,96") or a file: `.npy` of N integers, or text
/// (integers separated by spaces, commas or line breaks, e.g. MDM's results_len.txt).
/// @throws h3d::Error naming the file (or the option) for anything else.
std::vector<std::size_t> parse_lengths(const std::string& spec);

/// @brief Id stem of an input: its file name without extension, characters other than letters,
/// digits, '.', '-' and '_' replaced by '_', a leading '.' too ("clip" when nothing is left).
std::string import_stem(const std::string& path);

/// @brief Says what an input holds and how many clips it has (the header of an array; the whole
/// pickle of a results.npy, checked as import_file() checks it).
/// @throws h3d::Error naming the file (and the key of a results.npy).
ImportProbe probe_import(const std::string& path);

/// @brief Reads, checks, cuts, denormalises, decodes and encodes the clips of one input; nothing is
/// written. Clip ids are `stem` + the probe's suffixes.
/// @throws h3d::Error naming the file (and the key or clip) on any problem.
ImportedFile import_file(const std::string& path, const std::string& stem,
                         const ImportClipOptions& opt, EncodeWorkspace& ws);

/// @brief A whole `h3d import` run.
struct ImportJob {
  ImportClipOptions clip;
  std::vector<std::string> inputs;  ///< files, or folders (every *.npy below)
  std::string output;               ///< the HumanML3D root written
  int threads = 0;                  ///< 0 = all cores
  bool quiet = false;
  bool skip_existing = false;  ///< skip inputs whose clips all exist (after the probe)
  bool sync = false;           ///< fsync each output before renaming it into place
  std::string summary_path;    ///< JSON summary ("" = none)
  std::string command_line;    ///< recorded in the summary
};

/// @brief The input files of a run, in order (folders expanded, the same file given twice kept
/// once). @throws h3d::Error (a usage error) for a missing input.
std::vector<std::string> plan_import(const ImportJob& job);

/// @brief Imports every planned file, in parallel: an input whose ids collide with an earlier one's
/// gets its stem suffixed (STEM-2, STEM-3, ...; said as a warning); a failed input is named with
/// its problem and leaves no file; each clip's files are written atomically, its features last;
/// OUT/all.txt lists the ids it held before plus the clips written or skipped. Each result's
/// `output` is OUT; the JSON summary (job.summary_path) adds each input's clip ids ("clips").
batch::Summary run_import(const ImportJob& job, const std::vector<std::string>& inputs);

}  // namespace h3d::converters
