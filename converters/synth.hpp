#pragma once
/// @file
/// @brief `h3d synth`: the project's own sample motions, keyframed joint rotations played through
/// the forward kinematics of the HumanML3D target skeleton at 20 fps. No motion data from
/// elsewhere.
///
/// A motion file (data/motions/NAME.json) holds an id, its captions, a duration and keyframes.
/// The captions are `"captions": [{"text": "a person walks forward", "tokens": "a/DET person/NOUN
/// walk/VERB forward/ADV"}, ...]` (HumanML3D's texts: lower case, tokens word/POS with nouns and
/// verbs lemmatised), or a single `"caption"` with its `"tokens"`; a file with both forms or with
/// neither is an error. Each key is
/// `{"t": seconds, "pose": {"right_shoulder": [x, y, z], ...}, "root": {"offset": [x, y, z], "yaw":
/// deg, "lift": m}}` where each joint's rotation (degrees, R = Rz(z) Ry(y) Rx(x), in its parent's
/// frame) turns the bones below that joint. Between keys, rotations, root offset, yaw and lift are
/// interpolated with smoothstep easing; every frame is then put on the floor (lowest joint at
/// y = lift, 0 unless the body is in the air, as in a jump).

#include <array>
#include <cstddef>
#include <string>
#include <utility>
#include <vector>

#include "formats/corpus.hpp"

namespace h3d::converters {

struct SynthKey {
  double t = 0;                                             ///< s
  std::vector<std::pair<int, std::array<double, 3>>> pose;  ///< joint index, Euler XYZ in degrees
  std::array<double, 3> root_offset{0, 0, 0};               ///< m, added to the rest root position
  double root_yaw = 0;                                      ///< deg about +Y
  double root_lift = 0;  ///< m, height of the lowest joint above the floor (jumps)
};

struct SynthMotion {
  std::string id;
  std::vector<corpus::Caption> captions;  ///< at least one; texts/ID.txt holds them in order
  /// @brief The first caption.
  const corpus::Caption& caption() const { return captions.front(); }
  double fps = 20;
  double duration = 0;  ///< s
  std::vector<SynthKey> keys;
};

/// @brief Parses a motion file. @throws h3d::Error naming `name` on any problem (unknown joints,
/// keys out of order, missing fields, no caption or both caption forms, tokens that are not
/// word/POS pairs).
SynthMotion parse_motion(const std::string& json_text, const std::string& name);

/// @brief All `*.json` motions in a folder, sorted by file name. @throws h3d::Error.
std::vector<SynthMotion> load_motions(const std::string& dir);

/// @brief Joint positions (frames, 22, 3) of a motion; `frames` receives T = round(duration * fps)
/// + 1.
std::vector<double> synthesize(const SynthMotion& m, std::size_t& frames);

/// @brief The rest pose (22, 3) of the synthetic body, standing on the floor, facing +Z.
std::vector<double> rest_pose();

/// @brief Writes a HumanML3D root: new_joints/ID.npy, texts/ID.txt (every caption, one a line, in
/// corpus::format_caption's form) and all.txt. Returns the ids.
std::vector<std::string> write_synth_corpus(const std::vector<SynthMotion>& motions,
                                            const std::string& dir);

/// @brief Options of random_poses(): ranges of the joint rotations (degrees, Euler XYZ as in the
/// motion files) drawn uniformly for each pose.
struct RandomPoseOptions {
  double arm = 1.0;       ///< scales the ranges of shoulders and elbows (1 = the full human range)
  double leg = 1.0;       ///< scales the ranges of hips, knees and ankles
  double spine = 1.0;     ///< scales the ranges of the spine, neck and collars
  double body_tilt = 10;  ///< deg, random pitch and roll of the whole body
  double body_yaw = 10;   ///< deg, random heading of the whole body (0 = facing +Z)
};

/// @brief n random, humanly possible poses (n, 22, 3) of the synthetic body (the HumanML3D target
/// skeleton), each on the floor: a source of human-like training data the project can ship.
/// Deterministic for a seed.
std::vector<double> random_poses(std::size_t n, std::uint64_t seed,
                                 const RandomPoseOptions& opt = {});

/// @brief The bundled motions' folder (data/motions of the source tree, or $H3D_DATA/motions).
std::string default_motion_dir();

}  // namespace h3d::converters
