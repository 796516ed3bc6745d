#pragma once
/// @file
/// @brief A text-to-motion generator: the denoiser (diffusion/denoiser.hpp), its vocabulary, noise
/// schedule and feature normalisation, stored as one `.npz` model file, and sampling from text.
///
/// A generator is a diffusion model (a data predictor trained by denoising score matching: sample
/// with a probability-flow ODE solver, ~10-50 steps) or, after consistency distillation, a
/// consistency model f(x, t) = c_skip(t) x + c_out(t) F(x, t) (sample in 1-4 steps, the seed's
/// way). c_skip(t) = s^2 / (s^2 + u^2), c_out(t) = u / sqrt(s^2 + u^2) with u = 10000 (t - t_min)
/// and s = 0.5 (LCM's boundary condition on 1000 discrete steps scaled by 10): f(x, t_min) = x.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "diffusion/denoiser.hpp"
#include "diffusion/sampler.hpp"
#include "diffusion/schedule.hpp"
#include "diffusion/text.hpp"

namespace h3d::diffusion {

/// @brief What a model file holds besides the weights.
struct GeneratorInfo {
  DenoiserSpec spec;
  std::string schedule = "linear";
  bool consistency = false;       ///< distilled: sample with consistency steps
  double guidance_distilled = 1;  ///< the guidance the consistency model was distilled with
  int max_frames = 196;
  std::string trained_on;         ///< corpora and iterations, for `h3d generate --info`
};

/// @brief c_skip and c_out of the consistency parameterisation at time t.
void consistency_coefficients(const Schedule& sch, double t, double* c_skip, double* c_out);

struct GenerateOptions {
  int frames = 120;     ///< length of each sample (1..max_frames)
  int samples = 1;      ///< samples per text
  std::uint64_t seed = 1;
  /// "auto" (consistency for a distilled model, else dpm++2m), "consistency", or an ODE solver
  /// of sampler.hpp ("ddim", "euler", "heun", "dpm++2m").
  std::string sampler = "auto";
  int steps = 0;          ///< 0: 4 consistency steps, 20 ODE steps
  double guidance = -1;   ///< classifier-free guidance w; < 0: 2.5 for ODE solvers, 1 for consistency
};

struct GeneratedSample {
  std::vector<float> features;  ///< frames x 263, unnormalised (ready to decode)
  int frames = 0;
};

class Generator {
 public:
  Generator() = default;
  Generator(const GeneratorInfo& info, Vocabulary vocab, std::vector<double> mean,
            std::vector<double> std);

  /// @brief Reads a model file. @throws h3d::Error naming the file (missing tensors, shapes,
  /// damaged vocabulary or settings).
  static Generator load(const std::string& path);
  /// @brief Writes the model file atomically.
  void save(const std::string& path) const;

  const GeneratorInfo& info() const { return info_; }
  GeneratorInfo& info() { return info_; }
  const Vocabulary& vocab() const { return vocab_; }
  const Schedule& schedule() const { return schedule_; }
  const std::vector<double>& mean() const { return mean_; }
  const std::vector<double>& std() const { return std_; }
  Denoiser<float>& net() { return *net_; }
  const Denoiser<float>& net() const { return *net_; }

  /// @brief The data (or consistency) prediction of a batch, normalised features, columns b*T+t.
  /// words: per sequence; an empty list is the unconditional model.
  void predict(const nn::Mat<float>& x, double t, const std::vector<std::vector<int>>& words,
               const nn::Mat<float>& external, const std::vector<int>& lengths, int T,
               nn::Mat<float>& x0) const;

  /// @brief Samples from a text (its words through the vocabulary; `unknown` receives the words
  /// it does not know). @throws h3d::Error for bad options (frames, steps, sampler).
  std::vector<GeneratedSample> generate(const std::string& text, const GenerateOptions& opt,
                                        std::vector<std::string>* unknown = nullptr) const;
  /// @brief Samples from an external sentence embedding (a generator trained with them).
  std::vector<GeneratedSample> generate(const std::vector<float>& embedding,
                                        const GenerateOptions& opt) const;

 private:
  std::vector<GeneratedSample> sample(const std::vector<int>& words,
                                      const std::vector<float>& embedding,
                                      const GenerateOptions& opt) const;
  GeneratorInfo info_;
  Vocabulary vocab_;
  Schedule schedule_ = Schedule::linear();
  std::vector<double> mean_, std_;
  std::shared_ptr<Denoiser<float>> net_;
};

}  // namespace h3d::diffusion
