#pragma once
/// @file
/// @brief Training a generator (`h3d train-gen`): denoising score matching of the data predictor
/// on HumanML3D roots, then consistency distillation (LCM-style) so that 1-4 step sampling works.
///
/// Stage 1, denoising score matching: a batch of training clips (a random caption each, dropped to
/// the empty caption with probability cond_drop for classifier-free guidance), t ~ U(t_min,
/// t_max), x_t = alpha_t x0 + sigma_t eps, loss = mean squared error of the predicted x0 over the
/// clips' real frames (MDM's objective).
///
/// Stage 2, consistency distillation: the stage-1 model is the teacher; the student (initialised
/// from it) is the consistency function f(x, t) = c_skip(t) x + c_out(t) F(x, t). On a grid of
/// `distill_grid` intervals, for a random interval (t_lo, t_hi): x_hi = alpha x0 + sigma eps, one
/// DDIM step of the guided teacher (weight distill_guidance) gives x_lo, and the loss is
/// |f_student(x_hi, t_hi) - f_target(x_lo, t_lo)|^2 with the target network an exponential moving
/// average of the student (rate ema). The model file holds the target network.
///
/// Deterministic for a seed and a thread count's split of each batch (the shards are summed in a
/// fixed order). Checkpoints hold the networks, Adam's moments, the random state and the log:
/// a resumed run continues exactly.

#include <cstdint>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "diffusion/dataset.hpp"
#include "diffusion/denoiser.hpp"
#include "diffusion/generator.hpp"

namespace h3d::diffusion {

struct TrainGenOptions {
  std::vector<std::string> corpora;
  MotionSetOptions data;
  DenoiserSpec spec;  ///< vocab is set from the data
  std::string schedule = "linear";
  int min_word_count = 1;

  int iterations = 3000;          ///< stage 1
  int distill_iterations = 1000;  ///< stage 2 (0: a diffusion model, sampled with ODE solvers)
  int batch = 16;
  double lr = 3e-4, distill_lr = 1e-4, grad_clip = 1.0, cond_drop = 0.1;
  /// Learning rate of the denoising stage over its iterations: "constant" (lr throughout) or
  /// "cosine" (from lr down to lr_final x lr at the last iteration, half a cosine period): the
  /// late iterations settle into the minimum that a constant rate keeps stepping around.
  std::string lr_decay = "constant";
  double lr_final = 0.05;
  int distill_grid = 50;
  double ema = 0.95, distill_guidance = 2.0;
  /// Half of the training draws get up to still_pad x the clip's length of standing still (the
  /// clip's first and last pose, no velocity, both feet down) before and after it, so that a
  /// motion is not tied to its one length (for clips that start and end at rest, such as the
  /// bundled keyframed motions; 0 = off, HumanML3D's clips do not rest).
  double still_pad = 0;
  /// Each word of a training caption is left out with this probability (at least one kept), so
  /// that the text encoder learns from the parts of a caption as well as from the whole: a short
  /// paraphrase ("a person raises the right arm") lies among the captions' subsets instead of
  /// between whole captions of other motions (0 = off).
  double word_drop = 0;

  int threads = 0;  ///< 0: all cores (at most 2 shards per batch on 2 cores, ...)
  int validate_every = 100;
  int checkpoint_every = 500;
  std::string output;          ///< GEN.npz
  std::string checkpoint_dir;  ///< "" : OUTPUT.checkpoints
  bool resume = false;         ///< continue from the newest checkpoint in checkpoint_dir
  std::uint64_t seed = 1;
  double max_seconds = 0;  ///< stop (and save) after this long; 0 = no limit

  bool IsValid(std::string* why) const;
};

/// @brief One line of the training log (train.csv).
struct TrainGenRecord {
  std::string stage;  ///< "dsm" or "distill"
  int iteration = 0;  ///< within the stage, 1-based
  int total = 0;      ///< iterations of the stage
  double loss = 0;    ///< mean of the iterations since the last record
  double val_loss = std::numeric_limits<double>::quiet_NaN();
  double lr = 0;
  double seconds = 0;  ///< since the start of the run (resumed runs add up)
};

struct TrainGenResult {
  Generator generator;
  std::vector<TrainGenRecord> log;
  std::size_t train_clips = 0, validation_clips = 0;
  std::vector<std::string> skipped;
  std::size_t parameters = 0;
  bool stopped_early = false;  ///< max_seconds reached
  double seconds = 0;
};

/// @brief Runs both stages and writes the model file (and checkpoints). `on_record` receives every
/// record as it is made (progress). @throws h3d::Error for bad options, no usable data, a
/// checkpoint of another run, or files that cannot be written.
TrainGenResult train_generator(const TrainGenOptions& opt,
                               const std::function<void(const TrainGenRecord&)>& on_record = {});

/// @brief The denoising stage's learning rate at iteration `it` (1-based) of `iterations`.
double dsm_learning_rate(const TrainGenOptions& opt, int it);

/// @brief The log as CSV (stage,iteration,loss,val_loss,lr,seconds).
std::string train_log_csv(const std::vector<TrainGenRecord>& log);

}  // namespace h3d::diffusion
