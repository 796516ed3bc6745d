#pragma once
/// @file
/// @brief The generator's training data: HumanML3D roots (features `new_joint_vecs/ID.npy`, or
/// joints `new_joints/ID.npy` encoded by the project's encoder where a clip has no features, and
/// captions `texts/ID.txt`), mirrored copies with left and right swapped in the captions, a
/// validation split by clip, and the Mean/Std the generator normalises with.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "formats/corpus.hpp"

namespace h3d::diffusion {

inline constexpr std::size_t kFeatureDim = 263;
inline constexpr std::size_t kMaxFrames = 196;  ///< HumanML3D's longest clip (9.8 s at 20 fps)

/// @brief One training clip: unnormalised features (frames x 263, row-major) and its captions.
struct MotionClip {
  std::string id;  ///< "ROOTNAME/ID", "M" prefixed to the id for a mirror (HumanML3D's naming)
  std::size_t frames = 0;
  std::vector<float> features;
  std::vector<corpus::Caption> captions;
  /// With MotionSetOptions::text_embeddings: one external sentence embedding per caption.
  std::vector<std::vector<float>> embeddings;
  bool validation = false;
};

struct MotionSetOptions {
  bool mirror = true;             ///< add the mirror of every clip (captions' sides swapped)
  double validation = 0.1;  ///< fraction of clips (with their mirrors) held out, by a hash of the id (not of the root)
  /// Speeds each clip (and its mirror) is also played at, resampled from its joints and encoded
  /// (1 = the clip as read; e.g. {0.9, 1, 1.1} triples the data). Ids get "@0.9x".
  std::vector<double> speeds{1.0};
  std::size_t min_frames = 16;    ///< shorter clips are skipped (with a warning)
  std::size_t max_frames = kMaxFrames;  ///< longer clips are cut into pieces of at most this
  /// A folder name: each root's ROOT/NAME/ID.npy holds the external sentence embeddings of the
  /// clip's captions, (K, E) float, row k for caption line k (e.g. CLIP text features computed
  /// elsewhere). A mirror needs ROOT/NAME/MID.npy (of its swapped captions); without it the mirror
  /// is left out. "" = none (the generator reads words).
  std::string text_embeddings;
};

struct MotionSet {
  std::vector<MotionClip> clips;
  std::vector<std::string> skipped;  ///< "FILE: problem" of each clip left out
  std::size_t train_clips() const;
  std::size_t validation_clips() const;
};

/// @brief Reads the clips listed in each root's all.txt (every clip of new_joint_vecs/ or
/// new_joints/ where it has none). A damaged or unusable clip is skipped and named in `skipped`;
/// the rest goes on. @throws h3d::Error when no clip could be read.
MotionSet load_motion_set(const std::vector<std::string>& roots, const MotionSetOptions& opt);

/// @brief Mirror of a caption: the words left and right (and clockwise and counterclockwise)
/// exchanged, in the text (case kept) and in the tokens.
corpus::Caption mirror_caption(const corpus::Caption& c);

/// @brief Per-dimension mean and standard deviation over the training clips' frames; a standard
/// deviation below `min_std` (a constant dimension such as an unused foot contact) is raised to it.
void feature_statistics(const MotionSet& set, std::vector<double>& mean, std::vector<double>& std,
                        double min_std = 1e-2);

}  // namespace h3d::diffusion
