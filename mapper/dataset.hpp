#pragma once
/// @file
/// @brief Limb-specification datasets for training the angle network: specs of every frame of a
/// corpus (joints or features; mirrors included), split into training and validation BY CLIP (a
/// clip and its mirror always fall on the same side), optionally mixed with random human poses.
/// Stored as .npz.

#include <cstdint>
#include <string>
#include <vector>

#include "mapper/limb_spec.hpp"

namespace h3d::mapper {

struct DatasetOptions {
  SpecOptions spec;         ///< how specs are computed (heading, paper or robust mode)
  bool mirror = true;       ///< add the mirror of every clip that is not itself a mirror ("M" id)
  double validation = 0.2;  ///< fraction of clips held out for validation
  std::uint64_t seed = 1;   ///< for the split and the random poses
  std::size_t random_poses =
      0;  ///< synthetic human poses added (one-frame clips, converters::random_poses)
  int threads = 0;
  bool quiet = false;
  bool IsValid(std::string* why) const;
};

struct LimbDataset {
  std::vector<float> spec;         ///< (frames, 28)
  std::vector<std::int32_t> clip;  ///< (frames,) index into clip_names
  std::vector<std::string> clip_names;
  std::vector<std::uint8_t> validation;  ///< per clip: 1 = validation
  std::string spec_mode = "paper";
  std::vector<std::string> failures;  ///< inputs that could not be used, with their reasons

  std::size_t frames() const { return clip.size(); }
  /// @brief Frame indices of the training or validation split.
  std::vector<std::size_t> split(bool validation_side) const;
  /// @brief Writes spec, clip, validation, clip names and mode to an .npz. @throws h3d::Error.
  void save(const std::string& path) const;
  /// @brief @throws h3d::Error naming the file when it is not such a dataset.
  static LimbDataset load(const std::string& path);
};

/// @brief Builds a dataset from inputs (files, folders, HumanML3D roots; (T,22,3) joints, (T,263)
/// features or (T,4,7) specs). Inputs that fail are listed in `failures` and skipped.
/// @throws h3d::Error on usage errors (no input found, missing paths, bad options).
LimbDataset build_dataset(const std::vector<std::string>& inputs, const DatasetOptions& opt);

/// @brief True when a clip id is a mirror ("M" + id of a clip, HumanML3D's naming).
bool is_mirror_id(const std::string& id);

}  // namespace h3d::mapper
