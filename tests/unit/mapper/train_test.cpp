// Datasets (split by clip, mirrors beside their originals, save/load) and training (the loss falls,
// the network beats its initialisation, results reproducible for a seed).

#include <gtest/gtest.h>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>

#include "converters/synth.hpp"
#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "mapper/dataset.hpp"
#include "mapper/train.hpp"
#include "tests/support/test_support.hpp"

namespace fs = std::filesystem;
using namespace h3d;
using namespace h3d::mapper;

namespace {
// A folder of the bundled motions as joint clips.
std::string motions_folder() {
  const std::string dir = test::scratch_dir() + "/motions";
  converters::write_synth_corpus(converters::load_motions(converters::default_motion_dir()), dir);
  return dir;
}
}  // namespace

TEST(Dataset, SplitsByClipAndKeepsMirrorsBesideTheirOriginals) {
  DatasetOptions opt;
  opt.validation = 0.5;
  opt.quiet = true;
  opt.random_poses = 40;
  const LimbDataset d = build_dataset({motions_folder()}, opt);
  EXPECT_TRUE(d.failures.empty());
  const std::size_t motions = converters::load_motions(converters::default_motion_dir()).size();
  ASSERT_GE(motions, 32u);
  ASSERT_EQ(d.clip_names.size(), motions * 2 + 40);  // the motions, their mirrors, 40 poses
  for (std::size_t c = 0; c < d.clip_names.size(); ++c) {
    const std::string& n = d.clip_names[c];
    if (!is_mirror_id(n)) continue;
    const auto it = std::find(d.clip_names.begin(), d.clip_names.end(), n.substr(1));
    ASSERT_NE(it, d.clip_names.end()) << n;
    EXPECT_EQ(d.validation[c], d.validation[static_cast<std::size_t>(it - d.clip_names.begin())])
        << n;
  }
  // Every frame of a clip is on its clip's side; both sides are used.
  std::set<int> sides;
  for (std::size_t i = 0; i < d.frames(); ++i)
    sides.insert(d.validation[static_cast<std::size_t>(d.clip[i])]);
  EXPECT_EQ(sides.size(), 2u);
  EXPECT_EQ(d.split(false).size() + d.split(true).size(), d.frames());
  const std::string path = test::scratch_dir() + "/d.npz";
  d.save(path);
  const LimbDataset back = LimbDataset::load(path);
  EXPECT_EQ(back.spec, d.spec);
  EXPECT_EQ(back.clip, d.clip);
  EXPECT_EQ(back.clip_names, d.clip_names);
  EXPECT_EQ(back.validation, d.validation);
}

TEST(Dataset, DamagedInputsAreListedAndSkipped) {
  const std::string dir = motions_folder();
  std::ofstream(dir + "/new_joints/broken.npy") << "not an array";
  DatasetOptions opt;
  opt.quiet = true;
  const LimbDataset d = build_dataset({dir}, opt);
  ASSERT_EQ(d.failures.size(), 1u);
  EXPECT_NE(d.failures[0].find("broken.npy"), std::string::npos);
  EXPECT_THROW(build_dataset({test::scratch_dir() + "/nowhere"}, opt), Error);
}

TEST(Train, LossFallsAndTheBestCheckpointIsKept) {
  DatasetOptions dopt;
  dopt.quiet = true;
  dopt.random_poses = 300;
  dopt.validation = 0.2;
  const LimbDataset d = build_dataset({}, dopt);
  TrainOptions opt;
  opt.max_epochs = 30;
  opt.check_every = 5;
  opt.threads = 2;
  TrainReport rep;
  const AngleNet net = train_angle_net(d, RobotModel::nao(), opt, &rep);
  ASSERT_GE(rep.log.size(), 2u);
  EXPECT_LT(rep.log.back().train_loss, 0.5 * rep.log.front().train_loss);
  const auto val = d.split(true);
  std::vector<float> vs;
  for (std::size_t i : val) vs.insert(vs.end(), &d.spec[i * 28], &d.spec[i * 28] + 28);
  const NprReport r = evaluate_net(net, RobotModel::nao(), vs.data(), val.size());
  EXPECT_NEAR(r.total, rep.best_val_loss, 1e-6 * std::max(1.0, r.total));
  // Untrained network for comparison.
  AngleNet fresh(opt.net, RobotModel::nao().lower(), RobotModel::nao().upper());
  nn::Rng rng(opt.seed);
  fresh.mlp().init(rng);
  EXPECT_LT(r.total, 0.7 * evaluate_net(fresh, RobotModel::nao(), vs.data(), val.size()).total);
  EXPECT_NE(rep.csv().find("epoch,train_loss"), std::string::npos);
}

TEST(Train, ReproducibleForASeed) {
  DatasetOptions dopt;
  dopt.quiet = true;
  dopt.random_poses = 64;
  const LimbDataset d = build_dataset({}, dopt);
  TrainOptions opt;
  opt.max_epochs = 3;
  opt.threads = 2;
  opt.robot_samples = 64;
  const AngleNet a = train_angle_net(d, RobotModel::nao(), opt);
  const AngleNet b = train_angle_net(d, RobotModel::nao(), opt);
  EXPECT_EQ(a.mlp().layers[0].W.value, b.mlp().layers[0].W.value);
  TrainOptions bad = opt;
  bad.batch = 1;
  EXPECT_THROW(train_angle_net(d, RobotModel::nao(), bad), Error);
}

// The limbs architecture trains like the full one, and a network teacher (distillation) pulls the
// student's angles towards the teacher's.
TEST(Train, LimbsNetworkLearnsAndFollowsANetworkTeacher) {
  DatasetOptions dopt;
  dopt.quiet = true;
  dopt.random_poses = 256;
  const LimbDataset d = build_dataset({}, dopt);
  TrainOptions opt;
  opt.arch = "limbs";
  opt.limbs.arm_hidden = {16, 16};
  opt.limbs.leg_hidden = {16};
  opt.max_epochs = 20;
  opt.check_every = 5;
  opt.threads = 2;
  TrainReport rep;
  const AngleNet teacher = train_angle_net(d, RobotModel::nao(), opt, &rep);
  ASSERT_EQ(teacher.arch(), NetArch::kLimbs);
  EXPECT_LT(rep.log.back().train_loss, 0.7 * rep.log.front().train_loss);
  const std::string path = test::scratch_dir() + "/teacher.npz";
  teacher.save(path);

  auto distance = [&](const AngleNet& a, const AngleNet& b) {
    std::vector<float> qa(d.frames() * 21), qb(d.frames() * 21);
    AnglePredictor(a).predict(d.spec.data(), d.frames(), qa.data());
    AnglePredictor(b).predict(d.spec.data(), d.frames(), qb.data());
    double s = 0;
    for (std::size_t k = 0; k < qa.size(); ++k) s += (qa[k] - qb[k]) * (qa[k] - qb[k]);
    return s / static_cast<double>(qa.size());
  };
  TrainOptions student = opt;
  student.seed = 2;
  student.max_epochs = 40;
  const AngleNet alone = train_angle_net(d, RobotModel::nao(), student);
  student.teacher_model = path;
  student.teacher_weight = 1000;
  student.teacher_epochs = 80;  // still large at the end
  const AngleNet taught = train_angle_net(d, RobotModel::nao(), student);
  EXPECT_LT(distance(taught, teacher), 0.5 * distance(alone, teacher));
}
