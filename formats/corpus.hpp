#pragma once
/// @file
/// @brief The HumanML3D corpus layout: id lists and splits, caption files, Mean/Std pairs, and a
/// read-only consistency check of a whole tree.

#include <cstddef>
#include <string>
#include <vector>

#include "formats/npy.hpp"

namespace h3d::corpus {

inline constexpr const char* kFeatureDir = "new_joint_vecs";  ///< (T,263) float32 per clip
inline constexpr const char* kJointDir = "new_joints";        ///< (T,22,3) float32 per clip
inline constexpr const char* kTextDir = "texts";              ///< ID.txt caption files
inline constexpr const char* kSplits[] = {"all", "train", "val", "test", "train_val"};

/// @brief One word of a caption with its part-of-speech tag ("raise/VERB").
struct Token {
  std::string word, pos;
};

/// @brief One caption line: `caption#tok/POS tok/POS ...#start#end` (seconds; 0#0 = whole clip).
struct Caption {
  std::string text;
  std::vector<Token> tokens;
  double start = 0.0, end = 0.0;
};

/// @brief Reads an id list (one id a line; blank lines ignored, surrounding spaces trimmed).
/// @throws h3d::Error naming the file for unreadable files or ids with '/' or spaces inside.
std::vector<std::string> read_id_list(const std::string& path);

/// @brief Parses caption lines. A NaN start or end (present in the corpus) is read as 0.
/// @throws h3d::Error naming `name` and the line for malformed lines.
std::vector<Caption> parse_captions(const std::string& text, const std::string& name);

/// @brief Reads `texts/ID.txt`. @throws h3d::Error naming the file.
std::vector<Caption> read_captions(const std::string& path);

/// @brief One caption in the file format (no trailing newline).
std::string format_caption(const Caption& c);

/// @brief A feature normalisation pair: x_norm = (x - mean) / std.
struct Normalization {
  std::vector<double> mean, std;
  std::size_t dim() const { return mean.size(); }
};

/// @brief Loads a Mean/Std pair: both 1-d of one length, finite, std > 0.
/// @throws h3d::Error naming the offending file.
Normalization load_normalization(const std::string& mean_path, const std::string& std_path);

/// @brief A Mean/Std pair from values held in memory, with load_normalization()'s checks.
/// @throws h3d::Error naming `mean_name` or `std_name` (as the file) for the offending one.
Normalization make_normalization(std::vector<double> mean, std::vector<double> std,
                                 const std::string& mean_name, const std::string& std_name);

/// @brief The clips of a root in a split: the ids `ROOT/SPLIT.txt` lists (read_id_list), or, for
/// "all" without an all.txt, the stems of the `.npy` files in new_joint_vecs/ and new_joints/
/// (their union, sorted).
/// @throws h3d::Error naming the root when it is not a HumanML3D root or the split's list is
/// missing or unreadable.
std::vector<std::string> clip_ids(const std::string& root, const std::string& split = "all");

/// @brief The problem check() reports for the array of a feature file (features = true: (T, 12J-1))
/// or a joint file ((T, J, 3)): a bad shape, no frames, a NaN or infinity (with its frame); "" when
/// there is none.
std::string clip_array_problem(const npy::Array<float>& a, bool features);

/// @brief One clip of a root, as a reader of the corpus gets it.
struct ClipData {
  std::string id;
  bool has_features = false, has_joints = false;
  npy::Array<float> features;     ///< new_joint_vecs/ID.npy, (T, 263)
  npy::Array<float> joints;       ///< new_joints/ID.npy, (T, 22, 3)
  std::vector<Caption> captions;  ///< texts/ID.txt (empty when there is none)
};

/// @brief Reads clip `id` of `root`: its feature and joint files where present, each with
/// clip_array_problem()'s checks, and its captions.
/// @throws h3d::Error naming the file on its first problem, or naming the root when the clip has
/// neither a feature nor a joint file.
ClipData load_clip(const std::string& root, const std::string& id);

/// @brief True when `dir` looks like a HumanML3D root (has new_joint_vecs/ or new_joints/).
bool is_root(const std::string& dir);

/// @brief One finding of check().
struct Finding {
  enum class Level { kError, kWarning, kInfo };
  Level level = Level::kError;
  std::string file;     ///< the file concerned ("" for tree-wide findings)
  std::string message;  ///< what is wrong
};

/// @brief What check() found, with counts.
struct CheckReport {
  std::string root;
  std::size_t feature_files = 0, joint_files = 0, text_files = 0, frames = 0, captions = 0;
  std::vector<Finding> findings;
  std::size_t errors() const;
  std::size_t warnings() const;
  std::string to_json() const;
  std::string to_text(std::size_t max_listed = 200) const;
};

/// @brief Checks a HumanML3D tree without changing it: missing feature/joint/text pairs, unreadable
/// or damaged files, empty clips, NaN or infinite values, bad shapes, frame counts that disagree
/// between features and joints, ids in splits without files, malformed captions, a bad Mean/Std
/// pair.
/// @param threads worker threads (0 = all cores)
CheckReport check(const std::string& root, int threads = 0);

}  // namespace h3d::corpus
