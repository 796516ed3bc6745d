// corpus::: id lists, caption lines, Mean/Std pairs and the consistency check of a whole tree, on
// small trees built in a scratch folder with planted defects.

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "formats/corpus.hpp"
#include "formats/error.hpp"
#include "formats/npy.hpp"
#include "tests/support/test_support.hpp"
#include "tests/unit/formats/npy_builder.hpp"

namespace fs = std::filesystem;

namespace h3d {
namespace {

using corpus::Finding;

// What `fn` throws: an h3d::Error, or a test failure.
template <class F>
Error error_of(F fn) {
  try {
    fn();
  } catch (const Error& e) {
    return e;
  }
  ADD_FAILURE() << "no error thrown";
  return Error("", "");
}

// --- id lists ------------------------------------------------------------------------------------

TEST(CorpusIdList, TrimsAndSkipsBlankLines) {
  const std::string dir = test::scratch_dir();
  test::write_file(dir + "/train.txt", "000001\n  000002  \r\n\n\t\nM000003\n012314");
  EXPECT_EQ(corpus::read_id_list(dir + "/train.txt"),
            (std::vector<std::string>{"000001", "000002", "M000003", "012314"}));
  test::write_file(dir + "/empty.txt", "");
  EXPECT_TRUE(corpus::read_id_list(dir + "/empty.txt").empty());
}

TEST(CorpusIdList, BadIdsAreRejectedWithTheLine) {
  const std::string dir = test::scratch_dir();
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"000001\nsub/000002\n", "line 2: 'sub/000002' is not a clip id"},
      {"000001\n\n000 002\n", "line 3: '000 002' is not a clip id"},
      {"a\\b\n", "line 1"},
      {"..\n", "line 1: '..' is not a clip id"},
      {"x\ty\n", "line 1"},
  };
  for (const auto& [text, needle] : cases) {
    SCOPED_TRACE(text);
    const std::string p = dir + "/ids.txt";
    test::write_file(p, text);
    const Error e = error_of([&] { corpus::read_id_list(p); });
    EXPECT_EQ(e.file(), p);
    EXPECT_NE(e.problem().find(needle), std::string::npos) << e.what();
  }
  const Error e = error_of([&] { corpus::read_id_list(dir + "/absent.txt"); });
  EXPECT_EQ(e.file(), dir + "/absent.txt");
}

// --- captions ------------------------------------------------------------------------------------

TEST(CorpusCaptions, ParsesFieldsTokensAndTimes) {
  const auto caps = corpus::parse_captions(
      "a man kicks with his left leg.#a/DET man/NOUN kick/VERB with/ADP his/DET left/ADJ "
      "leg/NOUN#0.0#0.0\n"
      "\n"
      "someone waves#someone/PRON wave/VERB#1.5#4.25\r\n",
      "t.txt");
  ASSERT_EQ(caps.size(), 2u);
  EXPECT_EQ(caps[0].text, "a man kicks with his left leg.");
  ASSERT_EQ(caps[0].tokens.size(), 7u);
  EXPECT_EQ(caps[0].tokens[2].word, "kick");
  EXPECT_EQ(caps[0].tokens[2].pos, "VERB");
  EXPECT_EQ(caps[0].start, 0.0);
  EXPECT_EQ(caps[0].end, 0.0);
  EXPECT_EQ(caps[1].text, "someone waves");
  EXPECT_EQ(caps[1].start, 1.5);
  EXPECT_EQ(caps[1].end, 4.25);
}

TEST(CorpusCaptions, CaptionMayContainHash) {
  const auto caps =
      corpus::parse_captions("he does move #2, then #3#he/PRON do/VERB#0.5#2.0", "t.txt");
  ASSERT_EQ(caps.size(), 1u);
  EXPECT_EQ(caps[0].text, "he does move #2, then #3");
  ASSERT_EQ(caps[0].tokens.size(), 2u);
  EXPECT_EQ(caps[0].start, 0.5);
  EXPECT_EQ(caps[0].end, 2.0);
}

TEST(CorpusCaptions, NanTimesReadAsZeroAndEmptyTokensAreAllowed) {
  const auto caps =
      corpus::parse_captions("a person jumps#a/DET#nan#nan\nwalk##NaN#3.0\n", "t.txt");
  ASSERT_EQ(caps.size(), 2u);
  EXPECT_EQ(caps[0].start, 0.0);
  EXPECT_EQ(caps[0].end, 0.0);
  EXPECT_EQ(caps[1].start, 0.0);
  EXPECT_EQ(caps[1].end, 3.0);
  EXPECT_TRUE(caps[1].tokens.empty());
}

TEST(CorpusCaptions, MalformedLinesAreRejectedWithLineNumbers) {
  const std::string good = "fine#fine/ADJ#0.0#0.0\n";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {good + "no fields at all\n", "line 2: expected 'caption#tokens#start#end'"},
      {good + good + "two#fields\n", "line 3: expected"},
      {"three#fields#0.0\n", "line 1: expected"},
      {"#tok/NOUN#0.0#0.0\n", "line 1: empty caption"},
      {"   #tok#0.0#0.0\n", "line 1: empty caption"},
      {good + "\nx#t#abc#0.0\n", "line 3: start time 'abc' is not a non-negative number"},
      {"x#t#0.0#-1\n", "line 1: end time '-1'"},
      {"x#t#0.0#inf\n", "line 1: end time 'inf'"},
      {"x#t##0.0\n", "line 1: start time ''"},
      {"x#t#1.0s#2.0\n", "line 1: start time '1.0s'"},
      {"x#t#3.0#2.0\n", "line 1: end time is before start time"},
  };
  for (const auto& [text, needle] : cases) {
    SCOPED_TRACE(text);
    const Error e = error_of([&] { corpus::parse_captions(text, "texts/000001.txt"); });
    EXPECT_EQ(e.file(), "texts/000001.txt");
    EXPECT_NE(e.problem().find(needle), std::string::npos) << e.what();
  }
}

TEST(CorpusCaptions, FormatCaptionRoundTrips) {
  corpus::Caption c;
  c.text = "a person waves #1";
  c.tokens = {{"a", "DET"}, {"person", "NOUN"}, {"wave", "VERB"}, {"1", ""}};
  c.start = 1.5;
  c.end = 3.0;
  const std::string line = corpus::format_caption(c);
  EXPECT_EQ(line, "a person waves #1#a/DET person/NOUN wave/VERB 1#1.5#3.0");
  const auto back = corpus::parse_captions(line, "x");
  ASSERT_EQ(back.size(), 1u);
  EXPECT_EQ(back[0].text, c.text);
  EXPECT_EQ(back[0].start, c.start);
  EXPECT_EQ(back[0].end, c.end);
  ASSERT_EQ(back[0].tokens.size(), 4u);
  EXPECT_EQ(back[0].tokens[3].word, "1");
  EXPECT_EQ(back[0].tokens[3].pos, "");
}

TEST(CorpusCaptions, ReadCaptionsNamesTheFile) {
  const std::string dir = test::scratch_dir();
  test::write_file(dir + "/a.txt", "bad line\n");
  EXPECT_EQ(error_of([&] { corpus::read_captions(dir + "/a.txt"); }).file(), dir + "/a.txt");
  EXPECT_EQ(error_of([&] { corpus::read_captions(dir + "/b.txt"); }).file(), dir + "/b.txt");
}

// --- Mean/Std ------------------------------------------------------------------------------------

void save_vec(const std::string& path, const std::vector<double>& v) {
  npy::save(path, {v.size()}, v.data());
}

TEST(CorpusNormalization, LoadsAMatchingPair) {
  const std::string dir = test::scratch_dir();
  save_vec(dir + "/Mean.npy", {1, 2, 3});
  std::vector<float> s{0.5f, 1.0f, 2.0f};
  npy::save(dir + "/Std.npy", {3}, s.data());  // float32 is fine too
  const auto n = corpus::load_normalization(dir + "/Mean.npy", dir + "/Std.npy");
  EXPECT_EQ(n.dim(), 3u);
  EXPECT_EQ(n.mean, (std::vector<double>{1, 2, 3}));
  EXPECT_EQ(n.std, (std::vector<double>{0.5, 1, 2}));
}

TEST(CorpusNormalization, ErrorsNameTheOffendingFile) {
  const std::string dir = test::scratch_dir();
  const std::string mean = dir + "/Mean.npy", std = dir + "/Std.npy";
  const double nan = std::numeric_limits<double>::quiet_NaN();
  struct Case {
    std::vector<std::size_t> mean_shape;
    std::vector<double> mean_v, std_v;
    std::string bad_file, needle;
  };
  const std::vector<Case> cases = {
      {{2, 2}, {1, 2, 3, 4}, {1, 1, 1, 1}, mean, "expected a 1-d array (D,), got shape (2, 2)"},
      {{0}, {}, {}, mean, "got shape (0,)"},
      {{3}, {1, nan, 3}, {1, 1, 1}, mean, "entry 1 is not finite"},
      {{3}, {1, 2, 3}, {1, 1}, std, "has 2 entries but " + mean + " has 3"},
      {{3}, {1, 2, 3}, {1, 0, 1}, std, "entry 1 is 0.000000, a standard deviation must be > 0"},
      {{3}, {1, 2, 3}, {1, 1, -2}, std, "entry 2 is -2.000000"},
      {{3},
       {1, 2, 3},
       {1, 1, std::numeric_limits<double>::infinity()},
       std,
       "entry 2 is not finite"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.needle);
    npy::save(mean, c.mean_shape, c.mean_v.data());
    save_vec(std, c.std_v);
    const Error e = error_of([&] { corpus::load_normalization(mean, std); });
    EXPECT_EQ(e.file(), c.bad_file);
    EXPECT_NE(e.problem().find(c.needle), std::string::npos) << e.what();
  }
  fs::remove(std);
  EXPECT_EQ(error_of([&] { corpus::load_normalization(mean, std); }).file(), std);
  test::write_file(mean, "garbage");
  EXPECT_EQ(error_of([&] { corpus::load_normalization(mean, std); }).file(), mean);
}

// --- check() -------------------------------------------------------------------------------------

constexpr std::size_t kFrames = 45;
const std::vector<std::string> kIds = {"000001", "000002", "M000001"};

void save_features(const std::string& path, std::size_t frames, std::size_t dim = 263) {
  std::vector<float> v(frames * dim);
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = static_cast<float>(i % 17) * 0.01f;
  npy::save(path, {frames, dim}, v.data());
}

void save_joints(const std::string& path, std::size_t frames, std::size_t joints = 22,
                 std::size_t last = 3) {
  std::vector<float> v(frames * joints * last);
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = static_cast<float>(i % 13) * 0.1f;
  npy::save(path, {frames, joints, last}, v.data());
}

// A small, consistent HumanML3D root.
std::string clean_tree() {
  const std::string root = test::scratch_dir() + "/HumanML3D";
  for (const std::string& id : kIds) {
    save_features(root + "/new_joint_vecs/" + id + ".npy", kFrames);
    save_joints(root + "/new_joints/" + id + ".npy", kFrames);
    fs::create_directories(root + "/texts");
    test::write_file(root + "/texts/" + id + ".txt",
                     "a person walks forward#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0\n"
                     "someone walks#someone/PRON walk/VERB#nan#nan\n");
  }
  save_vec(root + "/Mean.npy", std::vector<double>(263, 0.1));
  save_vec(root + "/Std.npy", std::vector<double>(263, 1.0));
  test::write_file(root + "/all.txt", "000001\n000002\nM000001\n");
  test::write_file(root + "/train.txt", "000001\nM000001\n");
  test::write_file(root + "/val.txt", "000002\n");
  test::write_file(root + "/test.txt", "");
  return root;
}

// The findings of `level` about `file` whose message holds `needle`.
std::size_t count_findings(const corpus::CheckReport& rep, Finding::Level level,
                           const std::string& file, const std::string& needle) {
  std::size_t n = 0;
  for (const Finding& f : rep.findings)
    if (f.level == level && f.file == file && f.message.find(needle) != std::string::npos) ++n;
  return n;
}

std::string dump(const corpus::CheckReport& rep) {
  return rep.to_text();
}

TEST(CorpusCheck, CleanTreeHasNoErrorsOrWarnings) {
  const std::string root = clean_tree();
  EXPECT_TRUE(corpus::is_root(root));
  for (int threads : {1, 2}) {
    const auto rep = corpus::check(root, threads);
    EXPECT_EQ(rep.errors(), 0u) << dump(rep);
    EXPECT_EQ(rep.warnings(), 0u) << dump(rep);
    EXPECT_EQ(rep.feature_files, 3u);
    EXPECT_EQ(rep.joint_files, 3u);
    EXPECT_EQ(rep.text_files, 3u);
    EXPECT_EQ(rep.frames, 3 * kFrames);
    EXPECT_EQ(rep.captions, 6u);
    EXPECT_NE(rep.to_json().find("\"errors\": 0"), std::string::npos);
  }
}

struct Defect {
  const char* name;
  void (*plant)(const std::string& root);
  const char* file;  // relative to the root
  const char* needle;
  Finding::Level level;
};

const Defect kDefects[] = {
    {"missing joints partner",
     [](const std::string& r) { fs::remove(r + "/new_joints/000002.npy"); },
     "new_joint_vecs/000002.npy", "has no new_joints/000002.npy", Finding::Level::kError},
    {"missing features partner",
     [](const std::string& r) { fs::remove(r + "/new_joint_vecs/M000001.npy"); },
     "new_joints/M000001.npy", "has no new_joint_vecs/M000001.npy", Finding::Level::kError},
    {"empty clip", [](const std::string& r) { save_features(r + "/new_joint_vecs/000002.npy", 0); },
     "new_joint_vecs/000002.npy", "empty clip (0 frames)", Finding::Level::kError},
    {"NaN clip",
     [](const std::string& r) {
       auto a = npy::load<float>(r + "/new_joint_vecs/000001.npy");
       a.data[7 * 263 + 100] = std::numeric_limits<float>::quiet_NaN();
       a.data[9 * 263] = std::numeric_limits<float>::quiet_NaN();
       npy::save(r + "/new_joint_vecs/000001.npy", a);
     },
     "new_joint_vecs/000001.npy", "contains NaN (first at frame 7)", Finding::Level::kError},
    {"infinite joints",
     [](const std::string& r) {
       auto a = npy::load<float>(r + "/new_joints/000002.npy");
       a.data[3 * 66 + 5] = -std::numeric_limits<float>::infinity();
       npy::save(r + "/new_joints/000002.npy", a);
     },
     "new_joints/000002.npy", "contains infinity (first at frame 3)", Finding::Level::kError},
    {"bad feature shape",
     [](const std::string& r) { save_features(r + "/new_joint_vecs/000001.npy", kFrames, 100); },
     "new_joint_vecs/000001.npy", "bad shape (45, 100), expected (T, 263)", Finding::Level::kError},
    {"bad joint shape",
     [](const std::string& r) { save_joints(r + "/new_joints/000001.npy", kFrames, 22, 2); },
     "new_joints/000001.npy", "bad shape (45, 22, 2), expected (T, 22, 3)", Finding::Level::kError},
    {"truncated file",
     [](const std::string& r) {
       const std::string p = r + "/new_joints/000001.npy";
       fs::resize_file(p, fs::file_size(p) - 5);
     },
     "new_joints/000001.npy", "truncated data", Finding::Level::kError},
    {"split id without a file",
     [](const std::string& r) {
       test::write_file(r + "/train.txt", "000001\n009999\nM000001\n008888\n");
     },
     "train.txt", "2 ids have no clip file (first: 009999)", Finding::Level::kError},
    {"malformed split",
     [](const std::string& r) { test::write_file(r + "/val.txt", "000002\nbad id\n"); }, "val.txt",
     "line 2: 'bad id' is not a clip id", Finding::Level::kError},
    {"malformed caption",
     [](const std::string& r) {
       test::write_file(r + "/texts/000002.txt", "fine#fine/ADJ#0.0#0.0\nno separators here\n");
     },
     "texts/000002.txt", "line 2: expected 'caption#tokens#start#end'", Finding::Level::kError},
    {"caption file without captions",
     [](const std::string& r) { test::write_file(r + "/texts/000002.txt", "\n\n"); },
     "texts/000002.txt", "has no caption", Finding::Level::kError},
    {"bad Std",
     [](const std::string& r) {
       std::vector<double> s(263, 1.0);
       s[17] = 0;
       save_vec(r + "/Std.npy", s);
     },
     "Std.npy", "entry 17 is 0.000000", Finding::Level::kError},
    {"Std of the wrong length",
     [](const std::string& r) { save_vec(r + "/Std.npy", std::vector<double>(250, 1.0)); },
     "Std.npy", "has 250 entries", Finding::Level::kError},
    {"Mean without Std", [](const std::string& r) { fs::remove(r + "/Std.npy"); }, "Mean.npy",
     "has no partner Std.npy", Finding::Level::kError},
    {"Mean of another skeleton",
     [](const std::string& r) {
       save_vec(r + "/Mean.npy", std::vector<double>(251, 0.0));
       save_vec(r + "/Std.npy", std::vector<double>(251, 1.0));
     },
     "new_joint_vecs/000001.npy", "has 263 feature columns but Mean.npy has 251",
     Finding::Level::kError},
    {"clip without captions", [](const std::string& r) { fs::remove(r + "/texts/M000001.txt"); },
     "M000001", "has no texts/M000001.txt", Finding::Level::kWarning},
    {"frame counts disagree",
     [](const std::string& r) { save_joints(r + "/new_joints/000002.npy", kFrames + 1); },
     "new_joints/000002.npy", "has 46 frames but its features have 45", Finding::Level::kWarning},
};

TEST(CorpusCheck, EachPlantedDefectIsFoundAlone) {
  for (const Defect& d : kDefects) {
    SCOPED_TRACE(d.name);
    const std::string root = clean_tree();
    d.plant(root);
    const auto rep = corpus::check(root, 2);
    // Findings name files by their path below the root; a clip without captions by its id.
    const std::string file = std::string(d.file) == "M000001" ? d.file : root + "/" + d.file;
    EXPECT_EQ(count_findings(rep, d.level, file, d.needle), 1u) << dump(rep);
    if (d.level == Finding::Level::kError) {
      // "Mean of another skeleton" flags every feature file; every other defect is one error.
      const std::size_t expected =
          std::string(d.name) == "Mean of another skeleton" ? kIds.size() : 1;
      EXPECT_EQ(rep.errors(), expected) << dump(rep);
      EXPECT_EQ(rep.warnings(), 0u) << dump(rep);
    } else {
      EXPECT_EQ(rep.errors(), 0u) << dump(rep);
      EXPECT_EQ(rep.warnings(), 1u) << dump(rep);
    }
  }
}

TEST(CorpusCheck, AllDefectsInOneTreeAreEachFound) {
  const std::string root = clean_tree();
  // Defects on different files, so that none hides another.
  fs::remove(root + "/new_joints/000002.npy");             // missing pair
  save_features(root + "/new_joint_vecs/M000001.npy", 0);  // empty clip
  auto a = npy::load<float>(root + "/new_joint_vecs/000001.npy");
  a.data[263 * 2] = std::numeric_limits<float>::quiet_NaN();
  npy::save(root + "/new_joint_vecs/000001.npy", a);             // NaN clip
  save_joints(root + "/new_joints/000001.npy", kFrames, 21, 4);  // bad shape
  test::write_file(root + "/test.txt", "777777\n");              // split id without a file
  test::write_file(root + "/texts/000001.txt", "a#b#c\n");       // malformed caption
  std::vector<double> s(263, 1.0);
  s[0] = -1;
  save_vec(root + "/Std.npy", s);  // bad Std
  const auto rep = corpus::check(root, 2);
  auto has = [&](const std::string& rel, const std::string& needle) {
    return count_findings(rep, Finding::Level::kError, root + "/" + rel, needle) == 1;
  };
  EXPECT_TRUE(has("new_joint_vecs/000002.npy", "has no new_joints/000002.npy")) << dump(rep);
  EXPECT_TRUE(has("new_joint_vecs/M000001.npy", "empty clip")) << dump(rep);
  EXPECT_TRUE(has("new_joint_vecs/000001.npy", "contains NaN (first at frame 2)")) << dump(rep);
  EXPECT_TRUE(has("new_joints/000001.npy", "bad shape (45, 21, 4)")) << dump(rep);
  EXPECT_TRUE(has("test.txt", "1 ids have no clip file (first: 777777)")) << dump(rep);
  EXPECT_TRUE(has("texts/000001.txt", "line 1: expected")) << dump(rep);
  EXPECT_TRUE(has("Std.npy", "entry 0 is -1.000000")) << dump(rep);
  EXPECT_EQ(rep.errors(), 7u) << dump(rep);
  const std::string json = rep.to_json();
  EXPECT_NE(json.find("\"errors\": 7"), std::string::npos) << json;
}

TEST(CorpusCheck, ReportOfFilesNamedInAnyBytesIsValidJson) {
  const std::string root = clean_tree();
  save_features(root + "/new_joint_vecs/\xff\xfe.npy", kFrames);  // no partner: an error naming it
  const auto rep = corpus::check(root, 1);
  EXPECT_EQ(rep.errors(), 1u) << dump(rep);
  std::string json;
  ASSERT_NO_THROW(json = rep.to_json());
  EXPECT_NE(json.find("\xef\xbf\xbd\xef\xbf\xbd.npy"), std::string::npos) << json;
}

TEST(CorpusCheck, NotARoot) {
  const std::string dir = test::scratch_dir();
  EXPECT_FALSE(corpus::is_root(dir));
  const auto rep = corpus::check(dir, 1);
  EXPECT_EQ(rep.errors(), 1u);
  EXPECT_EQ(count_findings(rep, Finding::Level::kError, dir,
                           "has neither new_joint_vecs/ nor new_joints/"),
            1u);
  const auto missing = corpus::check(dir + "/absent", 1);
  EXPECT_EQ(count_findings(missing, Finding::Level::kError, dir + "/absent", "is not a folder"),
            1u);
}

}  // namespace
}  // namespace h3d
