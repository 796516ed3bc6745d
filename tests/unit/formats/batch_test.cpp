// batch::: planning inputs into jobs, stable sharding, the parallel loop and JSON summaries.

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <map>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "formats/batch.hpp"
#include "formats/error.hpp"
#include "tests/support/test_support.hpp"
#include "tests/unit/formats/npy_builder.hpp"

namespace fs = std::filesystem;

namespace h3d {
namespace {

using batch::Job;
using batch::Result;
using batch::Summary;

void touch(const std::string& path) {
  fs::create_directories(fs::path(path).parent_path());
  test::write_file(path, "x");
}

std::vector<std::string> outputs(const std::vector<Job>& jobs) {
  std::vector<std::string> out;
  for (const Job& j : jobs) out.push_back(j.output_rel);
  return out;
}

std::vector<std::string> inputs(const std::vector<Job>& jobs) {
  std::vector<std::string> out;
  for (const Job& j : jobs) out.push_back(j.input);
  return out;
}

const batch::CorpusMapping kToJoints{"new_joint_vecs", "new_joints"};

// --- plan ----------------------------------------------------------------------------------------

TEST(BatchPlan, FilesBecomeTheirNamesInInputOrder) {
  const std::string d = test::scratch_dir();
  touch(d + "/a/x.npy");
  touch(d + "/b/y.npy");
  const auto jobs = batch::plan({d + "/b/y.npy", d + "/a/x.npy"}, kToJoints, "");
  EXPECT_EQ(inputs(jobs), (std::vector<std::string>{d + "/b/y.npy", d + "/a/x.npy"}));
  EXPECT_EQ(outputs(jobs), (std::vector<std::string>{"y.npy", "x.npy"}));
}

TEST(BatchPlan, FoldersKeepRelativePathsSorted) {
  const std::string d = test::scratch_dir();
  for (const char* f : {"tree/sub/a.npy", "tree/b.npy", "tree/sub/deep/c.npy", "tree/notes.txt",
                        "tree/.hidden.npy", "tree/sub/.b.npy.h3dtmp.1.0"})
    touch(d + "/" + f);
  for (const std::string& in : {d + "/tree", d + "/tree/"}) {
    SCOPED_TRACE(in);
    std::vector<std::string> roots;
    const auto jobs = batch::plan({in}, kToJoints, "", &roots);
    EXPECT_EQ(outputs(jobs), (std::vector<std::string>{"b.npy", "sub/a.npy", "sub/deep/c.npy"}));
    EXPECT_EQ(jobs[1].input, (fs::path(in) / "sub/a.npy").string());
    EXPECT_TRUE(roots.empty());
  }
  fs::create_directories(d + "/empty");
  EXPECT_TRUE(batch::plan({d + "/empty"}, kToJoints, "").empty());
}

TEST(BatchPlan, HumanML3DRootMapsFeatureFolderToJointFolder) {
  const std::string d = test::scratch_dir();
  const std::string root = d + "/HumanML3D";
  for (const char* f : {"new_joint_vecs/000002.npy", "new_joint_vecs/000001.npy",
                        "new_joints/000001.npy", "texts/000001.txt", "Mean.npy", "Std.npy"})
    touch(root + "/" + f);
  std::vector<std::string> roots;
  const auto jobs = batch::plan({root}, kToJoints, "", &roots);
  EXPECT_EQ(outputs(jobs),
            (std::vector<std::string>{"new_joints/000001.npy", "new_joints/000002.npy"}));
  EXPECT_EQ(inputs(jobs), (std::vector<std::string>{root + "/new_joint_vecs/000001.npy",
                                                    root + "/new_joint_vecs/000002.npy"}));
  EXPECT_EQ(roots, std::vector<std::string>{root});
  // The other direction reads new_joints/.
  const auto back = batch::plan({root}, {"new_joints", "new_joint_vecs"}, "");
  EXPECT_EQ(outputs(back), std::vector<std::string>{"new_joint_vecs/000001.npy"});
  // Without a mapping a root is a plain folder.
  EXPECT_EQ(batch::plan({root}, {}, "").size(), 5u);
}

TEST(BatchPlan, PrefixGoesBeforeEachFileName) {
  const std::string d = test::scratch_dir();
  touch(d + "/root/new_joint_vecs/000001.npy");
  touch(d + "/tree/sub/a.npy");
  touch(d + "/file.npy");
  const auto jobs = batch::plan({d + "/root", d + "/tree", d + "/file.npy"}, kToJoints, "M");
  EXPECT_EQ(outputs(jobs),
            (std::vector<std::string>{"new_joints/M000001.npy", "sub/Ma.npy", "Mfile.npy"}));
}

TEST(BatchPlan, CollidingOutputsAreAnError) {
  const std::string d = test::scratch_dir();
  touch(d + "/a/x.npy");
  touch(d + "/b/x.npy");
  try {
    batch::plan({d + "/a/x.npy", d + "/b/x.npy"}, kToJoints, "");
    FAIL() << "no error";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(d + "/a/x.npy"), std::string::npos) << m;
    EXPECT_NE(m.find(d + "/b/x.npy"), std::string::npos) << m;
    EXPECT_NE(m.find("would both be written to x.npy"), std::string::npos) << m;
  }
  // A file and a folder holding a file of the same name.
  EXPECT_THROW(batch::plan({d + "/a/x.npy", d + "/b"}, kToJoints, ""), Error);
}

TEST(BatchPlan, TheSameInputTwiceIsOneJob) {
  const std::string d = test::scratch_dir();
  touch(d + "/a/x.npy");
  touch(d + "/a/y.npy");
  const auto jobs = batch::plan(
      {d + "/a/x.npy", d + "/a/x.npy", d + "/a/../a/x.npy", d + "/a", d + "/a/"}, kToJoints, "");
  EXPECT_EQ(outputs(jobs), (std::vector<std::string>{"x.npy", "y.npy"}));
}

TEST(BatchPlan, MissingInputIsAnErrorNamingIt) {
  const std::string d = test::scratch_dir();
  try {
    batch::plan({d + "/absent.npy"}, kToJoints, "");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.file(), d + "/absent.npy");
    EXPECT_EQ(e.problem(), "no such file or folder");
  }
}

// --- shard ---------------------------------------------------------------------------------------

std::vector<Job> many_jobs(std::size_t n, std::size_t first = 0) {
  std::vector<Job> jobs;
  for (std::size_t i = first; i < first + n; ++i) {
    const std::string id = std::to_string(100000 + i).substr(1);
    jobs.push_back({"in/" + id + ".npy", "new_joints/" + id + ".npy"});
  }
  return jobs;
}

TEST(BatchShard, StableHashIsFnv1a64) {
  EXPECT_EQ(batch::stable_hash(""), 0xcbf29ce484222325ull);
  EXPECT_EQ(batch::stable_hash("a"), 0xaf63dc4c8601ec8cull);
  EXPECT_EQ(batch::stable_hash("foobar"), 0x85944171f73967e8ull);
}

TEST(BatchShard, EveryJobInExactlyOneShard) {
  const auto jobs = many_jobs(1000);
  for (int n : {1, 2, 3, 4, 7, 16}) {
    SCOPED_TRACE(n);
    std::map<std::string, int> seen;
    for (int k = 0; k < n; ++k) {
      const auto part = batch::shard(jobs, k, n);
      // A subsequence of the jobs, in their order.
      auto it = jobs.begin();
      for (const Job& j : part) {
        it = std::find_if(it, jobs.end(),
                          [&](const Job& x) { return x.output_rel == j.output_rel; });
        ASSERT_NE(it, jobs.end());
        EXPECT_EQ(it->input, j.input);
        ++it;
        ++seen[j.output_rel];
      }
      // Roughly balanced: FNV-1a spreads consecutive ids evenly.
      EXPECT_GT(part.size(), 1000u / static_cast<unsigned>(n) * 6 / 10);
    }
    EXPECT_EQ(seen.size(), jobs.size());
    for (const auto& [name, times] : seen) EXPECT_EQ(times, 1) << name;
  }
}

TEST(BatchShard, AJobsShardDoesNotChangeWhenJobsAreAddedOrReordered) {
  const auto before = many_jobs(300);
  std::map<std::string, int> shard_of;
  for (int k = 0; k < 5; ++k)
    for (const Job& j : batch::shard(before, k, 5)) shard_of[j.output_rel] = k;
  auto after = many_jobs(700, 300);
  after.insert(after.end(), before.begin(), before.end());
  std::shuffle(after.begin(), after.end(), std::mt19937(42));
  std::size_t checked = 0;
  for (int k = 0; k < 5; ++k)
    for (const Job& j : batch::shard(after, k, 5)) {
      auto it = shard_of.find(j.output_rel);
      if (it == shard_of.end()) continue;
      EXPECT_EQ(it->second, k) << j.output_rel;
      ++checked;
    }
  EXPECT_EQ(checked, before.size());
}

TEST(BatchShard, ParseShardAcceptsKOfN) {
  EXPECT_EQ(batch::parse_shard("0/1"), std::make_pair(0, 1));
  EXPECT_EQ(batch::parse_shard("3/4"), std::make_pair(3, 4));
  EXPECT_EQ(batch::parse_shard("12/100"), std::make_pair(12, 100));
}

TEST(BatchShard, ParseShardRejectsMalformedValues) {
  for (const char* bad : {"",     "1",    "/",    "1/",    "/4",
                          "4/4",  "5/4",  "-1/4", "0/0",   "0/-2",
                          "a/b",  "1/4x", "1x/4", "1/4/5", " 1/4",
                          "1/ 4", "+1/4", "-0/4", "1.0/4", "99999999999/100000000000"}) {
    SCOPED_TRACE(bad);
    try {
      batch::parse_shard(bad);
      ADD_FAILURE() << "accepted";
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()),
                std::string("--shard expects K/N with 0 <= K < N (e.g. 0/4), got '") + bad + "'");
    }
  }
}

// --- threads -------------------------------------------------------------------------------------

TEST(BatchParallel, EveryIndexRunsExactlyOnce) {
  EXPECT_EQ(batch::thread_count(3), 3);
  EXPECT_GE(batch::thread_count(0), 1);
  for (int threads : {1, 2, 3, 8}) {
    SCOPED_TRACE(threads);
    std::vector<std::atomic<int>> hits(500);
    std::atomic<bool> bad_worker{false};
    batch::parallel_for(hits.size(), threads, [&](std::size_t i, int w) {
      if (w < 0 || w >= threads) bad_worker = true;
      ++hits[i];
    });
    EXPECT_FALSE(bad_worker);
    for (std::size_t i = 0; i < hits.size(); ++i) ASSERT_EQ(hits[i].load(), 1) << i;
  }
  int calls = 0;
  batch::parallel_for(0, 4, [&](std::size_t, int) { ++calls; });
  EXPECT_EQ(calls, 0);
}

TEST(BatchParallel, StopsHandingOutWorkWhenTheFlagIsSet) {
  std::atomic<bool> stop{true};
  std::atomic<int> calls{0};
  batch::parallel_for(
      100, 2, [&](std::size_t, int) { ++calls; }, &stop);
  EXPECT_EQ(calls.load(), 0);
  stop = false;
  batch::parallel_for(
      100, 1,
      [&](std::size_t i, int) {
        ++calls;
        if (i == 9) stop = true;
      },
      &stop);
  EXPECT_EQ(calls.load(), 10);
}

// --- Summary -------------------------------------------------------------------------------------

Result result(const std::string& in, Result::Status st, std::size_t frames = 0,
              const std::string& error = "") {
  Result r;
  r.input = in;
  r.status = st;
  r.frames = frames;
  r.error = error;
  if (st == Result::Status::kOk || st == Result::Status::kSkipped) r.output = "out/" + in;
  return r;
}

TEST(BatchSummary, ToJsonAndBackKeepsEveryField) {
  Summary s;
  s.command = "convert --to joints";
  s.shard = "1/3";
  s.seconds = 12.5;
  s.results.push_back(result("a.npy", Result::Status::kOk, 120));
  s.results.back().warnings = {"feet slide", "head \"low\""};
  s.results.push_back(result("b.npy", Result::Status::kFailed, 0, "b.npy: truncated data: ..."));
  s.results.push_back(result("c.npy", Result::Status::kSkipped));
  s.results.push_back(result("d.npy", Result::Status::kNotRun));
  const std::string dir = test::scratch_dir();
  test::write_file(dir + "/s.json", s.to_json());
  const Summary t = Summary::from_json_file(dir + "/s.json");
  EXPECT_EQ(t.command, s.command);
  EXPECT_EQ(t.shard, s.shard);
  EXPECT_EQ(t.seconds, s.seconds);
  ASSERT_EQ(t.results.size(), s.results.size());
  for (std::size_t i = 0; i < s.results.size(); ++i) {
    SCOPED_TRACE(i);
    EXPECT_EQ(t.results[i].input, s.results[i].input);
    EXPECT_EQ(t.results[i].output, s.results[i].output);
    EXPECT_EQ(t.results[i].status, s.results[i].status);
    EXPECT_EQ(t.results[i].error, s.results[i].error);
    EXPECT_EQ(t.results[i].warnings, s.results[i].warnings);
    EXPECT_EQ(t.results[i].frames, s.results[i].frames);
  }
  EXPECT_EQ(t.to_json(), s.to_json());
  // The counts in the text.
  const std::string j = s.to_json();
  EXPECT_NE(j.find("\"total\": 4"), std::string::npos) << j;
  EXPECT_NE(j.find("\"ok\": 1"), std::string::npos) << j;
  EXPECT_NE(j.find("\"failed\": 1"), std::string::npos) << j;
  EXPECT_NE(j.find("\"skipped\": 1"), std::string::npos) << j;
  EXPECT_NE(j.find("\"not_run\": 1"), std::string::npos) << j;
  EXPECT_NE(j.find("\"frames\": 120"), std::string::npos) << j;
}

TEST(BatchSummary, FileNamesThatAreNotUtf8DoNotBreakTheJson) {
  Summary s;
  s.command = "convert --to joints";
  s.results.push_back(
      result("clip\xff\xfe.npy", Result::Status::kFailed, 0, "clip\xff\xfe.npy: bad"));
  std::string json;
  ASSERT_NO_THROW(json = s.to_json());
  const std::string dir = test::scratch_dir();
  test::write_file(dir + "/s.json", json);
  const Summary t = Summary::from_json_file(dir + "/s.json");
  ASSERT_EQ(t.results.size(), 1u);
  EXPECT_EQ(t.results[0].input, "clip\xef\xbf\xbd\xef\xbf\xbd.npy");  // U+FFFD for each bad byte
  EXPECT_EQ(t.results[0].status, Result::Status::kFailed);
}

TEST(BatchSummary, FromJsonFileErrorsNameTheFile) {
  const std::string dir = test::scratch_dir();
  const std::vector<std::string> bad = {"not json",
                                        "[1, 2]",
                                        "{\"results\": []}",
                                        "{\"command\": \"c\"}",
                                        "{\"command\": \"c\", \"results\": [{\"status\": \"ok\"}]}",
                                        "{\"command\": 5, \"results\": []}"};
  for (std::size_t i = 0; i < bad.size(); ++i) {
    SCOPED_TRACE(bad[i]);
    const std::string p = dir + "/bad" + std::to_string(i) + ".json";
    test::write_file(p, bad[i]);
    try {
      Summary::from_json_file(p);
      ADD_FAILURE() << "accepted";
    } catch (const Error& e) {
      EXPECT_EQ(e.file(), p);
      EXPECT_NE(e.problem().find("not a summary written by h3d"), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(Summary::from_json_file(dir + "/absent.json"), Error);
}

TEST(BatchSummary, MergeConcatenatesSortsAndPrefersSuccess) {
  Summary a, b, c;
  a.command = b.command = c.command = "convert --to joints";
  a.shard = "0/3";
  a.seconds = 3;
  b.seconds = 5;
  c.seconds = 1;
  a.results = {result("z.npy", Result::Status::kOk, 10), result("m.npy", Result::Status::kFailed)};
  b.results = {result("a.npy", Result::Status::kOk, 5), result("m.npy", Result::Status::kOk, 7),
               result("q.npy", Result::Status::kOk, 2)};
  c.results = {result("q.npy", Result::Status::kFailed, 0, "q.npy: later failure"),
               result("f.npy", Result::Status::kFailed, 0, "first"),
               result("f.npy", Result::Status::kFailed, 0, "second")};
  const Summary m = Summary::merge({a, b, c});
  EXPECT_EQ(m.command, "convert --to joints");
  EXPECT_EQ(m.seconds, 5);
  std::vector<std::string> ins;
  for (const Result& r : m.results) ins.push_back(r.input);
  EXPECT_EQ(ins, (std::vector<std::string>{"a.npy", "f.npy", "m.npy", "q.npy", "z.npy"}));
  EXPECT_EQ(m.results[1].error, "second");              // the last failure
  EXPECT_EQ(m.results[2].status, Result::Status::kOk);  // success after a failure
  EXPECT_EQ(m.results[3].status, Result::Status::kOk);  // success before a failure
  EXPECT_EQ(m.count(Result::Status::kOk), 4u);
  EXPECT_EQ(m.frames(), 10u + 5 + 7 + 2);
  EXPECT_TRUE(Summary::merge({}).results.empty());
  Summary other = b;
  other.command = "convert --to features";
  EXPECT_THROW(Summary::merge({a, other}), Error);
}

TEST(BatchSummary, SummaryLineAndFailureList) {
  Summary s;
  s.seconds = 1.234;
  s.results = {result("a", Result::Status::kOk, 10),
               result("b", Result::Status::kFailed, 0, "b: bad"),
               result("c", Result::Status::kSkipped), result("d", Result::Status::kNotRun),
               result("e", Result::Status::kFailed, 0, "e: worse")};
  s.results[0].warnings = {"w"};
  EXPECT_EQ(
      batch::summary_line(s),
      "1 ok, 2 failed, 1 skipped, 1 not run (interrupted); 10 frames in 1.23 s; 1 with warnings\n");
  EXPECT_EQ(batch::failure_list(s), "failed: b: bad\nfailed: e: worse\n");
  EXPECT_EQ(batch::failure_list(s, 1), "failed: b: bad\n... and 1 more failures (see --summary)\n");
  EXPECT_STREQ(batch::status_name(Result::Status::kNotRun), "not_run");
}

}  // namespace
}  // namespace h3d
