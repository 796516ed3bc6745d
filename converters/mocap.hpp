#pragma once
/// @file
/// @brief Motion-capture import: BVH (and FBX, COLLADA, glTF, whatever assimp reads) evaluated
/// frame by frame to global node positions, mapped onto the 22 HumanML3D joints with a named joint
/// map, converted to metres and Y up, and resampled to 20 fps.
///
/// The steps, in order (docs/bvh.md, "h3d bvh import"):
/// 1. BVH text is checked first (inspect_bvh): channel names and counts, one data line of the right
///    length per declared frame, finite numbers. assimp does not check these (it reads the values
///    as one token stream and ignores position channels unless a joint has all six).
/// 2. assimp loads the scene; the animation is evaluated in double at any time: per node, the
///    position and scaling keys are interpolated linearly, the rotation keys by slerp, each series
///    on its own key times (FBX curves need not share them); nodes without a channel keep their
///    transformation. Global transforms are the products along the node tree.
/// 3. The joint map places each HumanML3D joint on a source node or between two (JointMapTerm);
///    each joint's alternatives are tried in order, and one that is missing from the file or makes
///    a zero-length bone to the joint's parent is passed over.
/// 4. Units (m per source unit) and the up axis are taken from the options or guessed from the leg
///    length and the feet-to-head direction; Z-up data becomes Y-up as the HumanML3D reference does
///    it (swap Y and Z, then negate X).
/// 5. The clip is sampled at 20 fps: by default at t0 + n / 20 s (interpolating between source
///    frames, so that 30 fps or 25 fps capture keeps its speed); `decimate` keeps every
///    int(src_fps / 20)-th source frame as the reference pipeline does (the same frames when the
///    ratio is an integer). A frame 0 that is an added reference pose (the cgspeed CMU conversion's
///    T-pose: integral rotations, then a jump to frame 1) is dropped.

#include <array>
#include <cstddef>
#include <string>
#include <vector>

namespace h3d::converters {

// --- Joint maps --------------------------------------------------------------------------------

/// @brief Where a HumanML3D joint is on the source skeleton.
struct JointMapTerm {
  enum class Kind {
    kNode,  ///< at node a
    kMix,   ///< (1 - w) * a + w * b
    kAlong  ///< at fraction w of the length of the node path from a to b
  };
  Kind kind = Kind::kNode;
  std::string a, b;  ///< source node names (b unused for kNode)
  double w = 0;
  /// @brief The term as written in a map file ("LeftUpLeg", "mix LeftShoulder LeftArm 0.5").
  std::string str() const;
};

/// @brief A joint map: for each of the 22 HumanML3D joints, alternatives tried in order.
struct JointMap {
  std::string name;                   ///< built-in name ("cmu") or the file's path
  std::vector<std::string> required;  ///< nodes that must exist for `auto` to consider this map
  std::array<std::vector<JointMapTerm>, 22> rules;
};

/// @brief Parses a joint map file's text (format: docs/bvh.md, "Joint maps").
/// @throws h3d::Error naming `name` and the line: unknown joints or keywords, missing joints, bad
/// numbers.
JointMap parse_joint_map(const std::string& text, const std::string& name);

/// @brief Reads and parses a joint map file. @throws h3d::Error naming the file.
JointMap load_joint_map(const std::string& path);

/// @brief The built-in maps' folder: $H3D_DATA/joint_maps, or data/joint_maps of the source tree.
std::string default_joint_map_dir();

/// @brief Names of the built-in maps (the `*.map` files of default_joint_map_dir()), sorted.
std::vector<std::string> builtin_joint_map_names();

/// @brief Resolves a --map value: "auto" (every built-in map, `auto_select` set), a built-in name,
/// or a map file. @throws h3d::Error for an unknown name or a bad file.
std::vector<JointMap> resolve_joint_maps(const std::string& spec, bool* auto_select);

// --- BVH text check ----------------------------------------------------------------------------

/// @brief What inspect_bvh() read from a BVH file.
struct BvhInfo {
  std::vector<std::string> joints;                 ///< ROOT and JOINT names, file order
  std::vector<std::vector<std::string>> channels;  ///< per joint, e.g. {"Zrotation", ...}
  std::size_t total_channels = 0;                  ///< values per frame line
  std::size_t frames = 0;
  double frame_time = 0;  ///< s
  /// Every rotation value of frame 0 is an integer (and frame 1's are not): the signature of the
  /// reference pose that the cgspeed CMU conversion puts before the motion.
  bool integral_first_frame = false;
};

/// @brief Checks a BVH file's structure and data as assimp will read it.
/// @throws h3d::Error naming `name` and the line: unknown keywords or channel names, channel sets
/// assimp would misread (position channels without all three rotations), zero frames, a frame
/// time <= 0, data lines whose value count disagrees with the channels, fewer or more data lines
/// than frames, values that are not finite numbers.
BvhInfo inspect_bvh(const std::string& text, const std::string& name);

// --- Source animation --------------------------------------------------------------------------

/// @brief One node of the source scene (parents come before their children).
struct SourceNode {
  std::string name;
  int parent = -1;
  bool helper = false;  ///< assimp's FBX pivot nodes ("...$AssimpFbx$..."): never matched by name
};

/// @brief Keys of one animated node, times in seconds.
struct SourceChannel {
  std::vector<double> pos_t, rot_t, scl_t;
  std::vector<std::array<double, 3>> pos, scl;
  std::vector<std::array<double, 4>> rot;  ///< unit quaternions (w, x, y, z)
  int pre = 0, post = 0;                   ///< assimp's aiAnimBehaviour outside the keys
};

/// @brief An animated node tree, evaluated in double. Built by load() (assimp) or by hand.
struct SourceAnimation {
  std::vector<SourceNode> nodes;
  std::vector<std::array<double, 12>> rest;  ///< local transform of each node, row-major 3x4
  std::vector<int> channel;                  ///< per node: index into channels, or -1
  std::vector<SourceChannel> channels;
  double start = 0, end = 0;  ///< s, the keys' time range
  double frame_rate = 0;      ///< source frames per second (0 = unknown)
  std::vector<std::string> warnings;

  /// @brief Loads a file through assimp (its first animation).
  /// @throws h3d::Error naming the file: unreadable, no animation, no nodes.
  static SourceAnimation load(const std::string& path);

  /// @brief Global positions (nodes x 3, row-major) at time t (s), in the file's units and axes.
  void positions(double t, std::vector<double>& out) const;

  /// @brief Index of the node a map names: exact name, else the same ignoring ASCII case, else the
  /// one whose name ends with it after a separator (":", "_", " ", ".", "-", "/"; so "LeftArm"
  /// finds "mixamorig:LeftArm"). -1 when absent, -2 when several nodes fit.
  int find(const std::string& name) const;
};

// --- Import ------------------------------------------------------------------------------------

/// @brief Options of import_motion(). Defaults: guess units and up axis, 20 fps by interpolation.
struct ImportOptions {
  std::vector<JointMap> maps;  ///< one map, or the candidates of `auto`
  bool auto_select = false;    ///< choose among `maps` (the one that fits best)
  double units = 0;            ///< m per source unit (0 = guess from the leg length)
  char up = 0;                 ///< 'y', 'z' (source up axis) or 0 = guess
  double fps = 20;             ///< output frame rate
  bool decimate = false;       ///< keep every int(src_fps / fps)-th source frame (the reference's)
  enum class FirstFrame { kAuto, kKeep, kDrop };
  FirstFrame first_frame = FirstFrame::kAuto;  ///< drop an added reference pose in frame 0

  /// @brief false with a reason when an option is out of range.
  bool IsValid(std::string* why) const;
};

/// @brief How a clip was imported.
struct ImportReport {
  std::string map;                      ///< the joint map used
  std::array<std::string, 22> matched;  ///< per HumanML3D joint, the term used
  double units = 0;                     ///< m per source unit
  std::string units_name;  ///< "cm", "cmu", ... or "fitted" (legs scaled to HumanML3D's)
  char up = 'y';
  double source_fps = 0;
  std::size_t source_frames = 0;  ///< frames of the source grid (after a dropped frame 0)
  bool dropped_first = false;
  std::vector<std::string> notes;     ///< what was guessed or chosen (map, units, up)
  std::vector<std::string> warnings;  ///< what looks wrong

  /// @brief "pelvis=Hips, left_hip=LeftUpLeg, ..." (22 entries).
  std::string mapping() const;
};

/// @brief An imported clip.
struct ImportedMotion {
  std::vector<double> joints;  ///< (frames, 22, 3), m, Y up, facing as captured
  std::size_t frames = 0;
  ImportReport report;
};

/// @brief Imports one file. @throws h3d::Error naming the file (bad BVH, nothing assimp reads, no
/// animation, a joint the map cannot place, non-finite positions).
ImportedMotion import_motion(const std::string& path, const ImportOptions& opt);

/// @brief Imports an animation already loaded (`name` names it in errors).
ImportedMotion import_motion(const SourceAnimation& anim, const ImportOptions& opt,
                             const std::string& name, const BvhInfo* bvh = nullptr);

/// @brief Named units: m, cm, mm, in, ft, cmu (the CMU BVH unit, 0.0254 / 0.45 m); or a positive
/// number of metres. @throws h3d::Error otherwise.
double parse_units(const std::string& s);

}  // namespace h3d::converters
