#pragma once
/// @file
/// @brief Training the angle network (`h3d train-net`): self-supervised, the target of every sample
/// is its own input spec; the loss is the NPR objective (the IK's smooth form, npr.hpp) of the
/// robot spec FK(q) of the predicted angles, differentiated through the forward kinematics
/// (analytic Jacobians). The seed's schedule: Adam (lr 1e-3, eps 1e-5), gradient-norm clip 1.0,
/// ReduceLROnPlateau (factor 0.1, patience 10, checked every 10 epochs), stop when lr < 1e-6.
/// Robot-reachable specs (random angles through FK) can be mixed in. Reproducible for a seed and a
/// thread count.

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "mapper/angle_net.hpp"
#include "mapper/collision.hpp"
#include "mapper/dataset.hpp"
#include "mapper/ik.hpp"
#include "mapper/robot_model.hpp"

namespace h3d::mapper {

struct TrainOptions {
  nn::MlpSpec net;  ///< architecture (seed: 28 -> 128 -> 128 -> 21, BatchNorm, ReLU)
  /// full: one MLP (the seed's); limbs: the arm and leg MLPs of angle_net.hpp, each with net's
  /// hidden widths (LimbLayout::from_model of the robot).
  std::string arch = "full";
  LimbNetSpec limbs;                       ///< widths and inputs of the limbs architecture
  NetOutput output = NetOutput::kSigmoid;  ///< the output layer (angle_net.hpp)
  int max_epochs = 3000;
  int batch = 64;
  double lr = 1e-3, adam_eps = 1e-5, clip_norm = 1.0;
  /// plateau: the seed's ReduceLROnPlateau; cosine: lr decays from lr to min_lr over max_epochs
  /// (for a fixed budget of epochs; better final accuracy when the validation loss keeps improving
  /// slowly).
  std::string schedule = "plateau";
  double plateau_factor = 0.1;
  int plateau_patience = 10;  ///< in checks
  int check_every = 10;       ///< epochs between validation checks
  double min_lr = 1e-6;       ///< stop when the learning rate falls below it
  int early_stop_checks =
      0;  ///< also stop after this many checks without a better validation loss (0 = off)
  double max_seconds = 0;         ///< also stop after this long (0 = no limit)
  std::size_t robot_samples = 0;  ///< robot-reachable specs added to the training set
  std::size_t random_poses =
      0;  ///< random human poses (converters::random_poses) added to training
  /// Scales the joint ranges of those poses (1 = the full human range; smaller gathers them
  /// nearer the everyday poses that motion corpora are made of).
  double random_pose_scale = 1.0;
  /// deg: the random pitch and roll of the whole body of those poses (leaning, bending over,
  /// lying down), uniform in [-tilt, tilt].
  double random_pose_tilt_deg = 10;
  /// Weight of |q - q_ik|^2 (rad^2, mean over joints): the IK's solution of each training sample
  /// (solved once, cold, before training) as a teacher beside the NPR loss; it decays linearly to 0
  /// over the first teacher_epochs epochs (0 = no teacher).
  double teacher_weight = 0;
  int teacher_epochs = 0;
  /// With a model file here, the teacher is that network's angles instead of the IK's
  /// (distillation: e.g. a wide network teaching a narrow, fast one).
  std::string teacher_model;
  double rotation_smoothing_deg = 1;  ///< the loss's pseudo-Huber delta (see npr.hpp)
  /// The self-collision penalty of the IK (collision.hpp) in the loss, so that the network's
  /// angles are free of contact without refinement (weight 0 = off, the seed).
  CollisionPenalty collision;
  NprWeights weights;
  std::uint64_t seed = 1;
  int threads = 0;                  ///< 0 = all cores
  std::string spec_mode = "paper";  ///< recorded in the model
  std::string hand_offset = "seed";

  bool IsValid(std::string* why) const;
};

/// @brief One line of the training log.
struct EpochLog {
  int epoch = 0;
  double train_loss = 0;  ///< mean minimised objective over the epoch's batches
  double val_loss = -1;   ///< the seed's NPR loss on the validation frames (-1: not checked)
  double val_position = -1, val_rotation_deg = -1;  ///< mean per-limb errors on validation
  double val_contact = -1;  ///< fraction of validation frames with a pair in contact
  double lr = 0;
  double seconds = 0;  ///< since the start
};

struct TrainReport {
  std::vector<EpochLog> log;
  int best_epoch = 0;
  double best_val_loss = -1;
  std::string stop_reason;
  std::size_t train_frames = 0, val_frames = 0;
  /// @brief CSV text: epoch,train_loss,val_loss,val_position,val_rotation_deg,lr,seconds,
  /// val_contact.
  std::string csv() const;
};

/// @brief Trains a network on a dataset (its validation split is used for checks and model
/// selection: the returned network is the best checked one). `progress` is called after every
/// epoch.
/// @throws h3d::Error for invalid options or an empty training split.
AngleNet train_angle_net(const LimbDataset& data, const RobotModel& model, const TrainOptions& opt,
                         TrainReport* report = nullptr,
                         const std::function<void(const EpochLog&)>& progress = {});

/// @brief Robot-reachable specs: n random angle vectors (uniform within the limits) through FK.
std::vector<float> robot_reachable_specs(const RobotModel& model, std::size_t n,
                                         std::uint64_t seed);

/// @brief The seed's NPR loss of a network on specs (frames x 28), mean over frames, and the mean
/// per-limb errors. Used for validation and by `h3d map --method net` reports.
/// @param contact_fraction optional: the fraction of frames in self-collision (collision.hpp).
NprReport evaluate_net(const AngleNet& net, const RobotModel& model, const float* specs,
                       std::size_t frames, int threads = 0, double* contact_fraction = nullptr);

}  // namespace h3d::mapper
