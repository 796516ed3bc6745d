#pragma once
/// @file
/// @brief One clip's mapping, whatever the method: the IK baselines (NLopt, Ceres) or the angle
/// signal network. What `h3d map` and `h3d pipeline` run per clip; one ClipMapper per thread.

#include <memory>
#include <string>
#include <vector>

#include "converters/convert_job.hpp"
#include "mapper/angle_net.hpp"
#include "mapper/collision.hpp"
#include "mapper/ik.hpp"
#include "mapper/kinematics.hpp"
#include "mapper/limb_spec.hpp"
#include "mapper/robot_model.hpp"

namespace h3d::mapper {

namespace detail {
struct FkBlock;
}

/// @brief How clips are mapped.
struct MappingSetup {
  bool use_net = false;           ///< the network instead of the IK
  IkOptions ik;                   ///< the IK (and its NPR weights, used by the summary)
  const AngleNet* net = nullptr;  ///< use_net: the model (must outlive the mappers)
  /// use_net: refine each frame's prediction by this many IK iterations (evaluations) started from
  /// it (0 = the network alone, the default). With the collision term a few raise the NPR rather
  /// than lower it (docs/net.md#results): the full IK's hundred-odd evaluations win it back.
  int refine_iterations = 0;
  /// use_net: the collision guard. A frame whose angles put a pair of the robot's capsules in
  /// contact (collision.hpp; the IK's collision term must be on) is re-solved by the IK started
  /// from the network's angles, with at most this many evaluations per group (0 = off), so that no
  /// frame is written in contact. The network is trained with the same collision term: the guard
  /// is a safety net for the few frames it misses, and the summary counts them. Started from the
  /// network's angles (within a run of guarded frames: from the frame before's, next to the
  /// solution, a third of the evaluations), and also from the other of the two where that ends
  /// in contact or further from the target than the network was; the lower objective is kept. 400:
  /// deep contacts (sitting on the floor) need up to about 460 evaluations over a frame's groups
  /// and starts; cut at 200, the IK's end point moved with float32 rounding of the input (a clip
  /// turned by 180 degrees mapped up to 0.26 rad apart on 3 frames of a reference clip), at 400 it
  /// does not.
  int guard_iterations = 400;
  /// Write the per-frame records in the .ik.json (summary_json()); off, it holds the clip's
  /// figures only.
  bool per_frame_json = false;
};

/// @brief One input clip of a mapping (h3d map, the Python module's map) and its result.
struct MapClip {
  converters::ClipWorkspace clip;  ///< clip.input: the array to map (set by the caller)
  converters::ClipOutput decoded;
  std::vector<double> spec, q;        ///< T x 28, T x dof (rad, double)
  std::vector<float> angles;          ///< T x dof: q as written (angle_within())
  IkClipSummary summary;              ///< what map() filled
  std::vector<std::string> warnings;  ///< from decoding and the limb specification
};

/// @brief (T, 4, 7), (4, 7) or (T, 28) limb specifications (leading size-1 dimensions ignored):
/// true, with T in *frames.
bool is_spec_shape(std::vector<std::size_t> shape, std::size_t* frames);

/// @brief The limb specification a clip of is_spec_shape() holds, as `h3d map` and `h3d report`
/// take it: its first opt.length frames (all without), copied into `spec` (T x 28). @return T.
/// @throws h3d::Error when opt asks for --denorm, --mirror or --smooth (they apply to joints and
/// features), on 0 frames, and on a NaN or infinite value (naming its frame).
std::size_t take_spec_clip(const converters::ClipOptions& opt, const npy::Array<double>& input,
                           std::size_t frames, std::vector<double>& spec);

/// @brief Maps clips for one thread. The model and the network must outlive it.
class ClipMapper {
 public:
  /// @throws h3d::Error when the IK options are invalid or use_net without a network.
  ClipMapper(const RobotModel& model, const MappingSetup& setup);
  ~ClipMapper();

  /// @brief Maps T frames of limb specifications (T x 28, row-major) to joint angles q (T x dof,
  /// rad, within the limits). Fills `summary` (per frame NPR and the closest pair; the network's
  /// frames count as converged, with message "network", or "network + collision guard").
  void map(const double* spec, std::size_t T, double* q, IkClipSummary& summary);

  /// @brief Maps the array in c.clip.input as h3d map does: limb specifications as they are;
  /// (T, 22, 3) joints or (T, 263) features converted with `clip` (converters::
  /// convert_human_clip: denormalise, cut, mirror, smooth) and their limb specification computed
  /// with `spec`; then map(). @return T.
  /// @throws h3d::Error (no file name) for another shape or what conversion, the limb
  /// specification or the mapping reject; `clip`'s conversions given a specification.
  std::size_t map_clip(const converters::ClipOptions& clip, const SpecOptions& spec, MapClip& c);

  /// @brief The clip's `.ik.json` text for a summary map() filled.
  std::string summary_json(const IkClipSummary& summary, const std::string& spec_mode) const;

 private:
  const RobotModel& model_;
  MappingSetup setup_;
  std::unique_ptr<IkSolver> solver_;  // the IK, or the network's refinement
  std::unique_ptr<IkSolver> guard_;   // the network's collision guard
  std::unique_ptr<SelfCollision> collision_;
  std::unique_ptr<AnglePredictor> predictor_;
  std::vector<float> specf_, qf_;
  std::vector<double> guard_q_;
  FkData<double> fk_;
  std::unique_ptr<detail::FkBlock> block_;  // the frames of a block (detail::fk_block_lanes())
};

/// @brief float32 of an angle clamped to [lo, hi] that stays within them after rounding (how
/// mapped angles are written).
float angle_within(double v, double lo, double hi);

}  // namespace h3d::mapper
