#pragma once
/// @file
/// @brief The HumanML3D corpus layout: id lists and splits, caption files, Mean/Std pairs, and a
/// read-only consistency check of a whole tree.

#include <cstddef>
#include <string>
#include <vector>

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
