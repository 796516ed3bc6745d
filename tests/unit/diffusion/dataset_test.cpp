#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "converters/synth.hpp"
#include "diffusion/dataset.hpp"
#include "formats/error.hpp"
#include "tests/support/test_support.hpp"

namespace h3d::diffusion {
namespace {
namespace fs = std::filesystem;

std::string synth_root(const std::string& name) {
  const std::string dir = test::scratch_dir() + "/diffusion_" + name;
  fs::remove_all(dir);
  converters::write_synth_corpus(converters::load_motions(converters::default_motion_dir()), dir);
  return dir;
}

TEST(DiffusionData, MirrorCaption) {
  corpus::Caption c = corpus::parse_captions(
      "Right hand up, then the left; turns clockwise.#right/ADJ hand/NOUN left/ADJ turn/VERB "
      "clockwise/ADV#0#0",
      "x")[0];
  const corpus::Caption m = mirror_caption(c);
  EXPECT_EQ(m.text, "Left hand up, then the right; turns counterclockwise.");
  EXPECT_EQ(m.tokens[0].word, "left");
  EXPECT_EQ(m.tokens[0].pos, "ADJ");
  EXPECT_EQ(m.tokens[2].word, "right");
  EXPECT_EQ(m.tokens[4].word, "counterclockwise");
  EXPECT_EQ(mirror_caption(m).text, c.text);
  // Words that only contain "left" are left alone.
  corpus::Caption d;
  d.text = "the person leftover brightly";
  EXPECT_EQ(mirror_caption(d).text, d.text);
}

TEST(DiffusionData, LoadsJointsRootsWithMirrorsAndSplit) {
  const std::string root = synth_root("load");
  const std::size_t n = corpus::read_id_list(root + "/all.txt").size();
  MotionSetOptions opt;
  opt.validation = 0.3;
  const MotionSet set = load_motion_set({root}, opt);
  EXPECT_TRUE(set.skipped.empty()) << set.skipped.front();
  ASSERT_EQ(set.clips.size(), 2 * n);
  std::size_t val = 0;
  for (const MotionClip& c : set.clips) {
    EXPECT_EQ(c.features.size(), c.frames * kFeatureDim);
    EXPECT_FALSE(c.captions.empty());
    EXPECT_LE(c.frames, kMaxFrames);
    val += c.validation;
  }
  int turning = 0;
  // A mirror sits in its source's split and has its sides swapped.
  for (const MotionClip& c : set.clips) {
    const auto slash = c.id.find('/');
    if (c.id[slash + 1] != 'M') continue;
    const std::string src = c.id.substr(0, slash + 1) + c.id.substr(slash + 2);
    const auto it = std::find_if(set.clips.begin(), set.clips.end(),
                                 [&](const MotionClip& o) { return o.id == src; });
    ASSERT_NE(it, set.clips.end()) << c.id;
    EXPECT_EQ(it->validation, c.validation);
    EXPECT_EQ(c.captions[0].text, mirror_caption(it->captions[0]).text);
    // Mirroring negates the root's angular velocity (feature 0).
    double a = 0, b = 0;
    for (std::size_t t = 0; t < std::min(c.frames, it->frames); ++t) {
      a += c.features[t * kFeatureDim];
      b += it->features[t * kFeatureDim];
    }
    if (std::abs(b) > 0.05) {  // a clip that turns: it turns the other way
      EXPECT_NEAR(a, -b, 0.05 * std::abs(b)) << c.id;
      ++turning;
    }
  }
  EXPECT_GT(turning, 0);
  EXPECT_EQ(set.validation_clips(), val);
  EXPECT_EQ(set.train_clips() + set.validation_clips(), set.clips.size());
  // The split is a function of the ids: the same on a second load.
  const MotionSet again = load_motion_set({root}, opt);
  for (std::size_t i = 0; i < set.clips.size(); ++i)
    EXPECT_EQ(again.clips[i].validation, set.clips[i].validation);

  std::vector<double> mean, sd;
  feature_statistics(set, mean, sd);
  ASSERT_EQ(mean.size(), kFeatureDim);
  for (double s : sd) EXPECT_GE(s, 1e-2);
  // Root height (feature 3) of a standing body: about 0.9-1 m.
  EXPECT_GT(mean[3], 0.7);
  EXPECT_LT(mean[3], 1.2);
}

TEST(DiffusionData, DamagedClipsAreSkippedAndNamed) {
  const std::string root = synth_root("damaged");
  const auto ids = corpus::read_id_list(root + "/all.txt");
  ASSERT_GE(ids.size(), 3u);
  {
    std::ofstream(root + "/new_joints/" + ids[0] + ".npy", std::ios::binary) << "garbage";
  }
  fs::remove(root + "/texts/" + ids[1] + ".txt");
  MotionSetOptions opt;
  opt.mirror = false;
  const MotionSet set = load_motion_set({root, root + "/nowhere"}, opt);
  EXPECT_EQ(set.clips.size(), ids.size() - 2);
  ASSERT_EQ(set.skipped.size(), 3u);
  EXPECT_NE(set.skipped[0].find(ids[0] + ".npy"), std::string::npos) << set.skipped[0];
  EXPECT_NE(set.skipped[1].find(ids[1] + ".txt"), std::string::npos) << set.skipped[1];
  EXPECT_NE(set.skipped[2].find("nowhere"), std::string::npos);
  EXPECT_THROW(load_motion_set({root + "/nowhere"}, opt), Error);
}

TEST(DiffusionData, SpeedVariants) {
  const std::string root = synth_root("speeds");
  MotionSetOptions opt;
  opt.mirror = false;
  opt.speeds = {0.5, 1.0};
  const MotionSet set = load_motion_set({root}, opt);
  const std::size_t n = corpus::read_id_list(root + "/all.txt").size();
  ASSERT_GE(set.clips.size(), 2 * n);  // slowed clips beyond 196 frames are cut in pieces
  int checked = 0;
  for (const MotionClip& c : set.clips) {
    const auto at = c.id.find("@0.5x");
    if (at == std::string::npos || c.id.find("#1") != std::string::npos) continue;
    const std::string src = c.id.substr(0, at);
    const auto it = std::find_if(set.clips.begin(), set.clips.end(),
                                 [&](const MotionClip& o) { return o.id == src || o.id == src + "#0"; });
    ASSERT_NE(it, set.clips.end()) << src;
    // Half the speed: about twice the frames (cut at 196), the same captions and split.
    EXPECT_NEAR(static_cast<double>(c.frames),
                std::min(196.0, 2.0 * static_cast<double>(it->frames)), 2.0)
        << c.id;
    EXPECT_EQ(c.captions[0].text, it->captions[0].text);
    EXPECT_EQ(c.validation, it->validation);
    // Root height (feature 3) runs through the same values.
    EXPECT_NEAR(c.features[3], it->features[3], 5e-3);
    ++checked;
  }
  EXPECT_GT(checked, 0);
  opt.speeds = {0.0};
  EXPECT_THROW(load_motion_set({root}, opt), Error);
}

TEST(DiffusionData, LongClipsAreCut) {
  const std::string root = synth_root("long");
  MotionSetOptions opt;
  opt.mirror = false;
  opt.max_frames = 40;
  const MotionSet set = load_motion_set({root}, opt);
  for (const MotionClip& c : set.clips) {
    EXPECT_LE(c.frames, 40u);
    EXPECT_GE(c.frames, opt.min_frames);
  }
  EXPECT_GT(set.clips.size(), corpus::read_id_list(root + "/all.txt").size());
}

}  // namespace
}  // namespace h3d::diffusion
