// CI-sized generator training on the project's own motions: the loss falls, a resumed run equals an
// uninterrupted one bit for bit, the model file samples, and bad runs are refused.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "converters/synth.hpp"
#include "diffusion/generator.hpp"
#include "diffusion/train.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/corpus.hpp"
#include "tests/support/test_support.hpp"

namespace h3d::diffusion {
namespace {
namespace fs = std::filesystem;

// The test's scratch folder (test::scratch_dir() empties it on every call: called once a test).
const std::string& base() {
  static std::string dir, test;
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string name = info ? info->name() : "";
  if (dir.empty() || test != name) {
    dir = test::scratch_dir();
    test = name;
  }
  return dir;
}

std::string corpus_root() {
  const std::string d = base() + "/corpus";
  if (!fs::exists(d + "/all.txt"))
    converters::write_synth_corpus(converters::load_motions(converters::default_motion_dir()), d);
  return d;
}

TrainGenOptions tiny(const std::string& name) {
  const std::string dir = base() + "/diffusion_train_" + name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  TrainGenOptions o;
  o.corpora = {corpus_root()};
  o.output = dir + "/gen.npz";
  o.spec.channels = 16;
  o.spec.blocks = 2;
  o.spec.attention_heads = 2;
  o.spec.word_dim = 8;
  o.data.max_frames = 48;
  o.batch = 4;
  o.iterations = 400;
  o.distill_iterations = 10;
  o.validate_every = 50;
  o.checkpoint_every = 200;
  o.lr = 2e-3;
  o.threads = 1;
  return o;
}

TEST(DiffusionTrain, LossFallsAndTheModelSamples) {
  TrainGenOptions o = tiny("learn");
  o.threads = 2;  // two shards of every batch
  const TrainGenResult r = train_generator(o);
  ASSERT_GE(r.log.size(), 7u);
  EXPECT_EQ(r.log.front().stage, "dsm");
  EXPECT_EQ(r.log.back().stage, "distill");
  // The zero-initialised network predicts the mean (loss about 1 in normalised units); after 400
  // iterations it predicts much better, on training and validation clips.
  const TrainGenRecord& first = r.log.front();
  const TrainGenRecord* last_dsm = nullptr;
  for (const auto& x : r.log)
    if (x.stage == "dsm") last_dsm = &x;
  EXPECT_LT(last_dsm->loss, 0.8 * first.loss);
  EXPECT_LT(last_dsm->val_loss, 0.9 * first.val_loss);
  EXPECT_GT(r.validation_clips, 0u);
  EXPECT_TRUE(r.skipped.empty());

  const Generator g = Generator::load(o.output);
  EXPECT_TRUE(g.info().consistency);
  EXPECT_EQ(g.vocab().size(), r.generator.vocab().size());
  EXPECT_EQ(g.vocab().idf(), r.generator.vocab().idf());  // the pooling weights travel with it
  EXPECT_FALSE(g.vocab().idf().empty());
  GenerateOptions go;
  go.frames = 40;
  go.samples = 2;
  std::vector<std::string> unknown;
  const auto a = g.generate("a person walks forward and zorbles", go, &unknown);
  ASSERT_EQ(a.size(), 2u);
  EXPECT_EQ(unknown, (std::vector<std::string>{"zorbles"}));
  for (const auto& s : a) {
    ASSERT_EQ(s.features.size(), 40u * 263u);
    for (float v : s.features) ASSERT_TRUE(std::isfinite(v));
  }
  EXPECT_NE(a[0].features, a[1].features);
  const auto b = g.generate("a person walks forward and", go);
  EXPECT_EQ(a[0].features, b[0].features);  // same seed, same noise (unknown words change nothing)
  go.seed = 2;
  EXPECT_NE(g.generate("a person walks forward", go)[0].features, a[0].features);
  go.sampler = "dpm++2m";
  EXPECT_THROW(g.generate("a person walks", go), Error);  // a consistency model
  go.sampler = "auto";
  go.frames = 400;
  EXPECT_THROW(g.generate("a person walks", go), Error);  // beyond max_frames
}

TEST(DiffusionTrain, ResumedRunEqualsUninterruptedRun) {
  TrainGenOptions full = tiny("full");
  const TrainGenResult a = train_generator(full);

  TrainGenOptions part = tiny("part");
  part.iterations = 200;
  part.distill_iterations = 0;
  train_generator(part);  // stops after 30 denoising iterations (a checkpoint at 200)
  part.iterations = full.iterations;
  part.distill_iterations = full.distill_iterations;
  part.resume = true;
  const TrainGenResult b = train_generator(part);

  ASSERT_EQ(a.log.size(), b.log.size());
  for (std::size_t i = 0; i < a.log.size(); ++i) {
    EXPECT_EQ(a.log[i].loss, b.log[i].loss) << i << " " << a.log[i].stage << a.log[i].iteration << " " << b.log[i].stage << b.log[i].iteration;
    EXPECT_EQ(a.log[i].val_loss, b.log[i].val_loss) << i;
  }
  const auto ta = a.generator.net().state(), tb = b.generator.net().state();
  ASSERT_EQ(ta.size(), tb.size());
  for (std::size_t i = 0; i < ta.size(); ++i) EXPECT_EQ(ta[i].data, tb[i].data) << ta[i].name;
}

TEST(DiffusionTrain, RefusesMixedRunsAndBadOptions) {
  TrainGenOptions o = tiny("refuse");
  o.iterations = 5;
  o.distill_iterations = 0;
  o.checkpoint_every = 5;
  train_generator(o);
  // A new run into a folder that holds checkpoints.
  EXPECT_THROW(train_generator(o), Error);
  // Resuming with other settings.
  o.resume = true;
  o.seed = 7;
  try {
    train_generator(o);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("another run"), std::string::npos) << e.what();
  }
  // --resume without checkpoints.
  TrainGenOptions n = tiny("nockpt");
  n.resume = true;
  EXPECT_THROW(train_generator(n), Error);
  std::string why;
  TrainGenOptions bad = tiny("bad");
  bad.batch = 0;
  EXPECT_FALSE(bad.IsValid(&why));
  bad = tiny("bad");
  bad.corpora.clear();
  EXPECT_FALSE(bad.IsValid(&why));
  bad = tiny("bad");
  bad.word_drop = 1;
  EXPECT_FALSE(bad.IsValid(&why));
  bad = tiny("bad");
  bad.corpora = {base() + "/no_such_root"};
  EXPECT_THROW(train_generator(bad), Error);
}

// Word dropout changes what the text encoder sees (so the run), the same way for a seed.
TEST(DiffusionTrain, WordDropIsDeterministicAndChangesTheRun) {
  auto run = [](const std::string& name, double p) {
    TrainGenOptions o = tiny(name);
    o.iterations = 30;
    o.distill_iterations = 0;
    o.validate_every = 10;
    o.word_drop = p;
    return train_generator(o);
  };
  const TrainGenResult off = run("off", 0), a = run("a", 0.4), b = run("b", 0.4);
  ASSERT_EQ(a.log.size(), b.log.size());
  bool differs = false;
  for (std::size_t i = 0; i < a.log.size(); ++i) {
    EXPECT_EQ(a.log[i].loss, b.log[i].loss) << i;
    differs |= a.log[i].loss != off.log[i].loss;
  }
  EXPECT_TRUE(differs);
  const auto ta = a.generator.net().state(), tb = b.generator.net().state();
  for (std::size_t i = 0; i < ta.size(); ++i) EXPECT_EQ(ta[i].data, tb[i].data) << ta[i].name;
}

// The cosine decay starts at lr, ends at lr_final x lr, falls monotonically; constant is flat.
TEST(DiffusionTrain, CosineLearningRateDecay) {
  TrainGenOptions o;
  o.iterations = 101;
  o.lr = 4e-4;
  EXPECT_EQ(dsm_learning_rate(o, 1), 4e-4);
  EXPECT_EQ(dsm_learning_rate(o, 101), 4e-4);
  o.lr_decay = "cosine";
  o.lr_final = 0.1;
  EXPECT_NEAR(dsm_learning_rate(o, 1), 4e-4, 1e-18);
  EXPECT_NEAR(dsm_learning_rate(o, 51), 0.5 * (4e-4 + 4e-5), 1e-15);
  EXPECT_NEAR(dsm_learning_rate(o, 101), 4e-5, 1e-18);
  for (int it = 2; it <= 101; ++it) EXPECT_LT(dsm_learning_rate(o, it), dsm_learning_rate(o, it - 1));
  std::string why;
  TrainGenOptions bad = tiny("bad_decay");
  bad.lr_decay = "linear";
  EXPECT_FALSE(bad.IsValid(&why));
  EXPECT_NE(why.find("--lr-decay"), std::string::npos) << why;
  bad = tiny("bad_decay");
  bad.lr_decay = "cosine";
  bad.lr_final = 0;
  EXPECT_FALSE(bad.IsValid(&why));
  // In a run: the log's rates follow the schedule, and the run differs from a constant rate's.
  TrainGenOptions c = tiny("cosine");
  c.iterations = 30;
  c.distill_iterations = 0;
  c.validate_every = 10;
  TrainGenOptions k = c;
  k.output = tiny("constant").output;
  c.lr_decay = "cosine";
  const TrainGenResult rc = train_generator(c), rk = train_generator(k);
  ASSERT_EQ(rc.log.size(), 3u);
  EXPECT_EQ(rc.log[1].lr, dsm_learning_rate(c, 20));
  EXPECT_EQ(rc.log[2].lr, dsm_learning_rate(c, 30));
  EXPECT_EQ(rk.log[2].lr, k.lr);
  EXPECT_NE(rc.log[0].loss, rk.log[0].loss);
}

TEST(DiffusionTrain, DamagedModelFilesAreNamed) {
  const std::string dir = base() + "/diffusion_damaged_model";
  fs::create_directories(dir);
  const std::string p = dir + "/gen.npz";
  { std::ofstream(p, std::ios::binary) << "PK\x03\x04 not really"; }
  try {
    Generator::load(p);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(p), std::string::npos) << e.what();
  }
  EXPECT_THROW(Generator::load(dir + "/missing.npz"), Error);
}

}  // namespace
}  // namespace h3d::diffusion

#include "formats/npy.hpp"

namespace h3d::diffusion {
namespace {

TEST(DiffusionTrain, ExternalTextEmbeddings) {
  // A root with embeddings beside it: ROOT/emb/ID.npy (4 captions x 8), the mirror's for the
  // first clip only (the other mirrors are left out), a damaged one for the second clip.
  TrainGenOptions o = tiny("emb");
  const std::string root = fs::path(o.output).parent_path().string() + "/root";
  fs::remove_all(root);
  converters::write_synth_corpus(converters::load_motions(converters::default_motion_dir()), root);
  const auto ids = corpus::read_id_list(root + "/all.txt");
  nn::Rng rng(3);
  for (std::size_t i = 0; i < ids.size(); ++i) {
    const std::size_t K = corpus::read_captions(root + "/texts/" + ids[i] + ".txt").size();
    // Clip 1's file is damaged: one row more than it has captions.
    const std::size_t rows = i == 1 ? K + 1 : K;
    std::vector<float> e(rows * 8);
    for (float& v : e) v = static_cast<float>(rng.normal());
    npy::save<float>(root + "/emb/" + ids[i] + ".npy", {rows, 8}, e.data());
    if (i == 0) npy::save<float>(root + "/emb/M" + ids[i] + ".npy", {K, 8}, e.data());
  }
  o.corpora = {root};
  o.data.text_embeddings = "emb";
  o.iterations = 20;
  o.distill_iterations = 5;
  o.validate_every = 10;
  const TrainGenResult r = train_generator(o);
  ASSERT_EQ(r.skipped.size(), 1u);
  EXPECT_NE(r.skipped[0].find(ids[1] + ".npy"), std::string::npos) << r.skipped[0];
  // The clips with embeddings and one mirror (pieces of 48 frames counted as clips).
  EXPECT_GT(r.train_clips + r.validation_clips, ids.size() - 1);
  const Generator g = Generator::load(o.output);
  EXPECT_EQ(g.info().spec.external_dim, 8);
  GenerateOptions go;
  go.frames = 30;
  std::vector<float> e(8, 0.5f);
  const auto a = g.generate(e, go);
  ASSERT_EQ(a.size(), 1u);
  EXPECT_EQ(a[0].features.size(), 30u * 263u);
  e[0] = 3.0f;
  EXPECT_NE(g.generate(e, go)[0].features, a[0].features);
  EXPECT_THROW(g.generate("a person walks", go), Error);
  EXPECT_THROW(g.generate(std::vector<float>(7, 0.f), go), Error);
}

}  // namespace
}  // namespace h3d::diffusion
