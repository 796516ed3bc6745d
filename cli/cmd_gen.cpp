// h3d train-gen and h3d generate: the text-to-motion generator of diffusion/.

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>

#include <nlohmann/json.hpp>

#include "cli/commands.hpp"
#include "converters/features.hpp"
#include "converters/motion_ops.hpp"
#include "converters/plausibility.hpp"
#include "converters/skeleton.hpp"
#include "diffusion/generator.hpp"
#include "diffusion/train.hpp"
#include "formats/corpus.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"
#include "validate/plot.hpp"

namespace fs = std::filesystem;

namespace h3d::cli {

std::string default_generator() { return files::data_dir() + "/diffusion/generator.npz"; }

int generate_root(const GenerateRequest& a, std::vector<std::pair<std::string, std::string>>* made,
                  nlohmann::json* summary) {
  const std::string model = a.model.empty() ? default_generator() : a.model;
  diffusion::Generator gen;
  try {
    gen = diffusion::Generator::load(model);
  } catch (const Error& e) {
    std::fprintf(stderr, "h3d generate: error: %s\n", e.what());
    return 2;
  }
  if ((a.texts.empty() && a.embeddings.empty()) || a.output.empty()) {
    std::fprintf(stderr, "h3d generate: error: --text (or --embedding) and -o are required\n");
    return 2;
  }
  if (!a.embeddings.empty() && !a.texts.empty() && a.texts.size() != a.embeddings.size()) {
    std::fprintf(stderr, "h3d generate: error: with --embedding, give one --text (the caption "
                         "written to texts/) per embedding, or none\n");
    return 2;
  }
  diffusion::GenerateOptions go;
  go.frames = a.frames;
  go.samples = a.samples;
  go.sampler = a.sampler;
  go.steps = a.steps;
  go.guidance = a.guidance;
  const auto& skel = converters::Skeleton::humanml3d();
  nlohmann::json clips = nlohmann::json::array();
  std::vector<std::string> ids;
  try {
    const std::size_t n = a.embeddings.empty() ? a.texts.size() : a.embeddings.size();
    for (std::size_t i = 0; i < n; ++i) {
      std::vector<std::string> unknown;
      go.seed = a.seed + 1000003ull * i;
      std::vector<diffusion::GeneratedSample> samples;
      std::string caption;
      if (a.embeddings.empty()) {
        caption = a.texts[i];
        samples = gen.generate(caption, go, &unknown);
      } else {
        const npy::Array<float> e = npy::load<float>(a.embeddings[i]);
        if (e.rank() > 2 || (e.rank() == 2 && e.dim(0) != 1))
          throw Error(a.embeddings[i], "shape " + npy::shape_str(e.shape) + " is not (E,) or (1, E)");
        caption = a.texts.empty() ? "(text embedding " + fs::path(a.embeddings[i]).filename().string() + ")"
                                  : a.texts[i];
        try {
          samples = gen.generate(e.data, go);
        } catch (const Error& x) {
          throw Error(a.embeddings[i], x.problem());
        }
      }
      if (!unknown.empty() && !a.quiet) {
        std::string u;
        for (const auto& w : unknown) u += (u.empty() ? "" : ", ") + w;
        std::fprintf(stderr, "h3d generate: words the generator does not know (ignored): %s\n",
                     u.c_str());
      }
      for (std::size_t s = 0; s < samples.size(); ++s) {
        char id[64];
        std::snprintf(id, sizeof id, "gen%03zu_%02zu", i, s);
        const auto& smp = samples[s];
        const std::size_t T = static_cast<std::size_t>(smp.frames);
        std::vector<double> f(smp.features.begin(), smp.features.end()), j(T * 66);
        converters::decode(f.data(), T, 22, j.data());
        const double bone_fix = a.fix_bones ? converters::fix_bone_lengths(j.data(), T, skel) : 0.0;
        const auto warnings = converters::plausibility_warnings(j.data(), T, skel);
        for (const auto& w : warnings)
          if (!a.quiet) std::fprintf(stderr, "h3d generate: %s: %s\n", id, w.c_str());
        std::vector<float> jf(j.begin(), j.end());
        corpus::Caption cap;
        cap.text = caption;
        files::write_atomic(a.output + "/" + corpus::kTextDir + "/" + id + ".txt",
                            corpus::format_caption(cap) + "\n");
        npy::save<float>(a.output + "/" + corpus::kFeatureDir + "/" + id + ".npy", {T, 263},
                         smp.features.data());
        npy::save<float>(a.output + "/" + corpus::kJointDir + "/" + id + ".npy", {T, 22, 3},
                         jf.data());
        ids.push_back(id);
        if (made) made->push_back({id, caption});
        clips.push_back({{"id", id},
                         {"text", caption},
                         {"frames", T},
                         {"unknown_words", unknown},
                         {"bone_length_fix_m", bone_fix},
                         {"warnings", warnings}});
      }
    }
    std::string all;
    for (const auto& id : ids) all += id + "\n";
    files::write_atomic(a.output + "/all.txt", all);
  } catch (const Error& e) {
    std::fprintf(stderr, "h3d generate: error: %s\n", e.what());
    return 2;
  }
  if (summary) *summary = clips;
  if (!a.quiet)
    std::printf("%s: %zu clips of %d frames (%s)\n", a.output.c_str(), ids.size(), a.frames,
                gen.info().consistency ? "consistency sampling" : "ODE sampling");
  return 0;
}

namespace {

struct TrainGenArgs {
  std::vector<std::string> corpora;
  std::string output, log, plot, checkpoints, schedule = "linear";
  int iterations = 3000, distill_iterations = 1000, batch = 16, channels = 128, blocks = 6,
      kernel = 3, heads = 4, word_dim = 64, jobs = 0, every = 100, checkpoint_every = 500,
      min_word_count = 1, distill_grid = 50;
  double lr = 3e-4, distill_lr = 1e-4, cond_drop = 0.1, validation = 0.1, max_seconds = 0,
         ema = 0.95, distill_guidance = 2.0, still_pad = 0, word_drop = 0, lr_final = 0.05;
  std::string lr_decay = "constant";
  std::size_t max_frames = 196;
  std::vector<double> speeds{1.0};
  std::string text_embeddings, text_pool = "attention";
  bool no_mirror = false, resume = false, quiet = false;
  std::uint64_t seed = 1;
  std::string summary;
};

struct GenerateArgs {
  GenerateRequest req;
  std::string summary;
  bool info = false;
};

int run_train_gen(const TrainGenArgs& a) {
  diffusion::TrainGenOptions o;
  o.corpora = a.corpora;
  o.output = a.output;
  o.checkpoint_dir = a.checkpoints;
  o.schedule = a.schedule;
  o.iterations = a.iterations;
  o.distill_iterations = a.distill_iterations;
  o.batch = a.batch;
  o.spec.channels = a.channels;
  o.spec.blocks = a.blocks;
  o.spec.kernel = a.kernel;
  o.spec.attention_heads = a.heads;
  o.spec.word_dim = a.word_dim;
  o.min_word_count = a.min_word_count;
  o.lr = a.lr;
  o.distill_lr = a.distill_lr;
  o.cond_drop = a.cond_drop;
  o.distill_grid = a.distill_grid;
  o.ema = a.ema;
  o.distill_guidance = a.distill_guidance;
  o.still_pad = a.still_pad;
  o.word_drop = a.word_drop;
  o.lr_decay = a.lr_decay;
  o.lr_final = a.lr_final;
  o.threads = a.jobs;
  o.validate_every = a.every;
  o.checkpoint_every = a.checkpoint_every;
  o.resume = a.resume;
  o.seed = a.seed;
  o.max_seconds = a.max_seconds;
  o.data.mirror = !a.no_mirror;
  o.data.validation = a.validation;
  o.data.max_frames = a.max_frames;
  o.data.speeds = a.speeds;
  o.data.text_embeddings = a.text_embeddings;
  o.spec.attention_pool = a.text_pool == "attention";
  std::string why;
  if (!o.IsValid(&why)) {
    std::fprintf(stderr, "h3d train-gen: error: %s\n", why.c_str());
    return 2;
  }
  const bool tty = isatty(fileno(stderr)) != 0;
  auto progress = [&](const diffusion::TrainGenRecord& r) {
    if (a.quiet) return;
    std::fprintf(stderr, "%s%-7s %6d/%-6d loss %.5f  val %.5f  lr %.2g  %.0f s%s", tty ? "\r" : "",
                 r.stage.c_str(), r.iteration, r.total, r.loss, r.val_loss, r.lr, r.seconds,
                 tty && r.iteration != r.total ? "   " : "\n");
    std::fflush(stderr);
  };
  diffusion::TrainGenResult res;
  try {
    res = diffusion::train_generator(o, progress);
  } catch (const Error& e) {
    std::fprintf(stderr, "h3d train-gen: error: %s\n", e.what());
    return 2;
  }
  for (const std::string& s : res.skipped) std::fprintf(stderr, "skipped: %s\n", s.c_str());
  const std::string base = fs::path(a.output).replace_extension("").string();
  const std::string log = a.log.empty() ? base + ".csv" : a.log;
  const std::string plot = a.plot.empty() ? base + ".png" : a.plot;
  try {
    files::write_atomic(log, diffusion::train_log_csv(res.log));
    validate::Series tr{"training loss", {}, {}, {31, 119, 180}, false};
    validate::Series va{"validation (x0 MSE at 5 noise levels)", {}, {}, {214, 39, 40}, false};
    for (const auto& r : res.log) {
      const double x = r.iteration + (r.stage == "distill" ? a.iterations : 0);
      tr.x.push_back(x);
      tr.y.push_back(r.loss);
      va.x.push_back(x);
      va.y.push_back(r.val_loss);
    }
    validate::PlotOptions po;
    po.title = "generator training: " + fs::path(a.output).filename().string() +
               " (denoising, then consistency distillation)";
    po.x_label = "iteration";
    po.y_label = "loss";
    po.log_y = true;
    if (a.distill_iterations > 0) po.vlines.push_back({static_cast<double>(a.iterations)});
    validate::line_plot_png(plot, {tr, va}, po);
    if (!a.summary.empty()) {
      nlohmann::json j = {{"model", a.output},
                          {"train_clips", res.train_clips},
                          {"validation_clips", res.validation_clips},
                          {"skipped", res.skipped},
                          {"parameters", res.parameters},
                          {"vocabulary", res.generator.vocab().size()},
                          {"seconds", res.seconds},
                          {"stopped_early", res.stopped_early},
                          {"consistency", res.generator.info().consistency}};
      if (!res.log.empty()) {
        j["final_loss"] = res.log.back().loss;
        j["final_val_loss"] = std::isfinite(res.log.back().val_loss)
                                  ? nlohmann::json(res.log.back().val_loss)
                                  : nlohmann::json();
      }
      files::write_atomic(a.summary, j.dump(2) + "\n");
    }
  } catch (const Error& e) {
    std::fprintf(stderr, "h3d train-gen: error: %s\n", e.what());
    return 1;
  }
  std::printf("%s: %zu parameters, %zu training clips (%zu validation), %zu words, %.0f s%s; log "
              "%s, curve %s\n",
              a.output.c_str(), res.parameters, res.train_clips, res.validation_clips,
              res.generator.vocab().size(), res.seconds,
              res.stopped_early ? " (stopped at --max-seconds)" : "", log.c_str(), plot.c_str());
  return res.skipped.empty() ? 0 : 1;
}

int run_generate(const GenerateArgs& a) {
  if (a.info) {
    const std::string model = a.req.model.empty() ? default_generator() : a.req.model;
    try {
      const diffusion::Generator gen = diffusion::Generator::load(model);
      const auto& in = gen.info();
      std::printf("%s: %s model, %s schedule, %d channels x %d blocks, %zu words, at most %d "
                  "frames\ntrained on %s\n",
                  model.c_str(),
                  in.consistency ? "consistency (1-4 steps)" : "diffusion (ODE solvers)",
                  in.schedule.c_str(), in.spec.channels, in.spec.blocks, gen.vocab().size(),
                  in.max_frames, in.trained_on.c_str());
    } catch (const Error& e) {
      std::fprintf(stderr, "h3d generate: error: %s\n", e.what());
      return 2;
    }
    return 0;
  }
  nlohmann::json clips;
  const int rc = generate_root(a.req, nullptr, &clips);
  if (rc == 0 && !a.summary.empty()) {
    try {
      files::write_atomic(a.summary, nlohmann::json({{"model", a.req.model.empty()
                                                                     ? default_generator()
                                                                     : a.req.model},
                                                      {"clips", clips}})
                                             .dump(2) +
                                         "\n");
    } catch (const Error& e) {
      std::fprintf(stderr, "h3d generate: error: %s\n", e.what());
      return 1;
    }
  }
  return rc;
}

}  // namespace

void add_gen(CLI::App& app, Registry& reg) {
  auto t = std::make_shared<TrainGenArgs>();
  CLI::App* tc = app.add_subcommand(
      "train-gen",
      "Train a text-to-motion generator on HumanML3D roots (features new_joint_vecs/ or joints\n"
      "new_joints/, captions texts/): denoising score matching of a data predictor over the\n"
      "normalised 263-dim features, then consistency distillation for 1-4 step sampling.\n"
      "Writes GEN.npz, GEN.csv (log) and GEN.png (loss curves); checkpoints in\n"
      "GEN.npz.checkpoints/ (--resume continues the newest). Exit 0 done, 1 some clips were\n"
      "skipped or an output could not be written, 2 usage error or no usable data.");
  tc->add_option("corpus", t->corpora, "HumanML3D roots")->required();
  tc->add_option("-o,--output", t->output, "Model file (.npz)")->required();
  tc->add_option("--iterations", t->iterations, "Denoising iterations (default 3000)")
      ->check(CLI::PositiveNumber);
  tc->add_option("--distill-iterations", t->distill_iterations,
                 "Consistency distillation iterations (default 1000; 0: a diffusion model)")
      ->check(CLI::NonNegativeNumber);
  tc->add_option("--batch", t->batch, "Clips per batch (default 16)")->check(CLI::Range(1, 4096));
  tc->add_option("--channels", t->channels, "Width of the denoiser (default 128)")
      ->check(CLI::Range(2, 4096));
  tc->add_option("--blocks", t->blocks, "Residual blocks (default 6)")->check(CLI::Range(1, 64));
  tc->add_option("--kernel", t->kernel, "Temporal kernel (odd, default 3)");
  tc->add_option("--heads", t->heads, "Attention heads (default 4; 0: no attention)");
  tc->add_option("--word-dim", t->word_dim, "Word embedding size (default 64)")
      ->check(CLI::Range(1, 4096));
  tc->add_option("--text-pool", t->text_pool,
                 "Pooling of the word embeddings: attention (learned, idf prior; default) or mean\n"
                 "(idf-weighted)")
      ->check(CLI::IsMember({"attention", "mean"}));
  tc->add_option("--min-word-count", t->min_word_count,
                 "Lemmas seen fewer times are unknown words (default 1)");
  tc->add_option("--schedule", t->schedule, "Noise schedule: linear (default) or cosine")
      ->check(CLI::IsMember({"linear", "cosine"}));
  tc->add_option("--lr", t->lr, "Adam learning rate of the denoising stage (default 3e-4)");
  tc->add_option("--distill-lr", t->distill_lr, "Learning rate of the distillation (default 1e-4)");
  tc->add_option("--cond-drop", t->cond_drop,
                 "Probability of the empty caption (classifier-free guidance; default 0.1)");
  tc->add_option("--distill-grid", t->distill_grid, "Intervals of the distillation grid (default 50)");
  tc->add_option("--distill-guidance", t->distill_guidance,
                 "Guidance of the teacher in the distillation (default 2)");
  tc->add_option("--still-pad", t->still_pad,
                 "Half of the draws get up to F x the clip's length of standing still around it\n"
                 "(clips that start and end at rest: a motion not tied to one length; default 0)");
  tc->add_option("--word-drop", t->word_drop,
                 "Each word of a training caption is left out with probability P (at least one\n"
                 "kept): the text encoder learns from parts of captions too (default 0)");
  tc->add_option("--lr-decay", t->lr_decay,
                 "Learning rate of the denoising stage: constant (default) or cosine (down to\n"
                 "--lr-final x --lr at the last iteration)")
      ->check(CLI::IsMember({"constant", "cosine"}));
  tc->add_option("--lr-final", t->lr_final,
                 "With --lr-decay cosine: the last iteration's rate as a fraction of --lr (default 0.05)");
  tc->add_option("--ema", t->ema, "Rate of the target network's moving average (default 0.95)");
  tc->add_option("--validation", t->validation, "Fraction of clips held out (default 0.1)");
  tc->add_option("--max-frames", t->max_frames, "Longer clips are cut (default 196)");
  tc->add_flag("--no-mirror", t->no_mirror, "Do not add mirrored clips");
  tc->add_option("--speeds", t->speeds,
                 "Comma-separated speeds every clip is also played at (default 1; e.g.\n"
                 "0.9,1,1.1 triples the data)")
      ->delimiter(',');
  tc->add_option("--text-embeddings", t->text_embeddings,
                 "NAME: read each clip's caption embeddings from ROOT/NAME/ID.npy ((K,E), one row\n"
                 "per caption line; mirrors from ROOT/NAME/MID.npy or left out) instead of words");
  tc->add_option("--seed", t->seed, "Seed (default 1)");
  tc->add_option("-j,--jobs", t->jobs, "Threads (default: all cores)")->check(CLI::NonNegativeNumber);
  tc->add_option("--every", t->every, "Record (and validate) every N iterations (default 100)")
      ->check(CLI::PositiveNumber);
  tc->add_option("--checkpoint-every", t->checkpoint_every, "Checkpoint every N iterations (default 500)")
      ->check(CLI::PositiveNumber);
  tc->add_option("--checkpoints", t->checkpoints, "Checkpoint folder (default GEN.npz.checkpoints)");
  tc->add_flag("--resume", t->resume, "Continue from the newest checkpoint");
  tc->add_option("--max-seconds", t->max_seconds, "Stop after this long, saving the model (0: no limit)");
  tc->add_option("--log", t->log, "Log CSV (default GEN.csv)");
  tc->add_option("--plot", t->plot, "Loss-curve PNG (default GEN.png)");
  tc->add_option("--summary", t->summary, "JSON summary file");
  tc->add_flag("-q,--quiet", t->quiet, "No progress lines");
  reg.push_back({tc, [t]() { return run_train_gen(*t); }});

  auto g = std::make_shared<GenerateArgs>();
  CLI::App* gc = app.add_subcommand(
      "generate",
      "Generate motion from text with a generator (default: the bundled one, data/diffusion/\n"
      "generator.npz): writes a HumanML3D root (new_joint_vecs/ID.npy features, new_joints/ID.npy\n"
      "decoded joints, texts/ID.txt, all.txt) ready for h3d pipeline. Exit 0 done, 2 usage error\n"
      "or a model that cannot be read.");
  gc->add_option("--text", g->req.texts, "Caption (repeat for several)");
  gc->add_option("--embedding", g->req.embeddings,
                 "An external sentence embedding (.npy, (E,)) instead of --text, for a generator\n"
                 "trained with train-gen --text-embeddings (repeat for several)");
  gc->add_option("-o,--output", g->req.output, "Output root");
  gc->add_option("--model", g->req.model, "Generator file (default: the bundled one)");
  gc->add_option("--frames", g->req.frames, "Frames per clip at 20 fps (default 120)");
  gc->add_option("--samples", g->req.samples, "Samples per text (default 1)");
  gc->add_option("--steps", g->req.steps, "Sampling steps (default 4 consistency, 20 ODE)");
  gc->add_option("--sampler", g->req.sampler,
                 "auto (default), consistency, ddim, euler, heun or dpm++2m")
      ->check(CLI::IsMember({"auto", "consistency", "ddim", "euler", "heun", "dpm++2m"}));
  gc->add_option("--guidance", g->req.guidance,
                 "Classifier-free guidance (default 2.5 for ODE solvers, 1 for consistency)");
  gc->add_option("--seed", g->req.seed, "Seed (default 1)");
  gc->add_option("--summary", g->summary, "JSON summary file");
  gc->add_flag("--info", g->info, "Print what the model is and exit");
  gc->add_flag("!--no-fix-bones", g->req.fix_bones,
               "Keep the decoded joints as generated (default: every bone at its median length)");
  gc->add_flag("-q,--quiet", g->req.quiet, "No messages");
  reg.push_back({gc, [g]() { return run_generate(*g); }});
}

}  // namespace h3d::cli
