// Unit tests of `h3d import` (converters/import_job.hpp): shapes told apart, lengths, captions,
// ids, MDM's results.npy (hand-written pickles; numpy-written ones where Debian's python3-numpy is
// installed), refused pickles, and whole runs (collisions, failures leaving no file, all.txt).

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "converters/features.hpp"
#include "converters/import_job.hpp"
#include "converters/motion_ops.hpp"
#include "converters/synth.hpp"
#include "formats/corpus.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"
#include "tests/support/test_support.hpp"

using namespace h3d;
using namespace h3d::converters;
namespace fs = std::filesystem;

namespace {

const Skeleton& sk() {
  return Skeleton::humanml3d();
}

// The bundled motion `id` as float32 joints (T, 22, 3), the first `keep` frames (0 = all).
std::vector<float> synth_joints(const std::string& id, std::size_t& frames, std::size_t keep = 0) {
  for (const auto& m : load_motions(default_motion_dir()))
    if (m.id == id) {
      const std::vector<double> j = synthesize(m, frames);
      if (keep && keep < frames) frames = keep;
      return std::vector<float>(j.begin(), j.begin() + static_cast<long>(frames * 66));
    }
  ADD_FAILURE() << "no bundled motion " << id;
  return {};
}

std::vector<float> encode_f(const std::vector<float>& joints, std::size_t T) {
  const std::vector<double> j(joints.begin(), joints.end());
  const std::vector<double> f = encode(j, T, sk());
  return std::vector<float>(f.begin(), f.end());
}

void write_bytes(const std::string& path, const std::string& bytes) {
  fs::create_directories(fs::path(path).parent_path());
  std::ofstream(path, std::ios::binary) << bytes;
}

// A .npy of dtype object holding `pickle` (what np.save writes for a dict with allow_pickle).
std::string object_npy(const std::string& pickle) {
  std::string header = "{'descr': '|O', 'fortran_order': False, 'shape': (), }";
  while ((10 + header.size() + 1) % 64) header += ' ';
  header += '\n';
  std::string out = std::string("\x93NUMPY\x01\x00", 8);
  out += static_cast<char>(header.size() & 0xff);
  out += static_cast<char>(header.size() >> 8);
  return out + header + pickle;
}

ImportClipOptions with_text(const std::string& t) {
  ImportClipOptions o;
  o.texts = {t};
  return o;
}

std::string error_of(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

bool have_numpy() {
  return test::run("/usr/bin/python3 -c 'import numpy' >/dev/null 2>&1") == 0;
}

}  // namespace

TEST(ImportLengths, CommaListFilesAndErrors) {
  EXPECT_EQ(parse_lengths("120,96, 3"), (std::vector<std::size_t>{120, 96, 3}));
  EXPECT_EQ(parse_lengths("42"), (std::vector<std::size_t>{42}));
  const std::string dir = test::scratch_dir();
  const std::string txt = dir + "/results_len.txt";
  write_bytes(txt, "120\n96\n\n7\n");
  EXPECT_EQ(parse_lengths(txt), (std::vector<std::size_t>{120, 96, 7}));
  const std::string np = dir + "/len.npy";
  const std::vector<std::int64_t> v = {50, 60};
  npy::save<std::int64_t>(np, {2}, v.data());
  EXPECT_EQ(parse_lengths(np), (std::vector<std::size_t>{50, 60}));
  EXPECT_NE(error_of([] { parse_lengths("12,,3"); }).find("empty entry"), std::string::npos);
  EXPECT_NE(error_of([&] { parse_lengths(dir + "/missing.txt"); }).find("no such file"),
            std::string::npos);
  write_bytes(dir + "/bad.txt", "12 1.5\n");
  EXPECT_NE(error_of([&] { parse_lengths(dir + "/bad.txt"); }).find("'1.5'"), std::string::npos);
  write_bytes(dir + "/empty.txt", "\n");
  EXPECT_NE(error_of([&] { parse_lengths(dir + "/empty.txt"); }).find("no lengths"),
            std::string::npos);
}

TEST(ImportIds, StemsAreSanitised) {
  EXPECT_EQ(import_stem("a/b/results.npy"), "results");
  EXPECT_EQ(import_stem("x/my run (2).npy"), "my_run__2_");
  EXPECT_EQ(import_stem("x/.hidden.npy"), "_hidden");
}

TEST(ImportShapes, ProbeTellsKindsAndCountsApart) {
  const std::string dir = test::scratch_dir();
  auto probe = [&](const std::string& name, const std::vector<std::size_t>& shape) {
    std::size_t n = 1;
    for (auto s : shape) n *= s;
    const std::vector<float> zeros(n, 0.f);
    npy::save<float>(dir + "/" + name, shape, zeros.data());
    return probe_import(dir + "/" + name);
  };
  ImportProbe p = probe("f.npy", {40, 263});
  EXPECT_EQ(p.kind, ImportKind::kFeatures);
  EXPECT_EQ(p.suffixes, (std::vector<std::string>{""}));
  p = probe("fb.npy", {3, 196, 263});
  EXPECT_EQ(p.kind, ImportKind::kFeatures);
  EXPECT_EQ(p.suffixes, (std::vector<std::string>{"_00", "_01", "_02"}));
  p = probe("j.npy", {40, 22, 3});
  EXPECT_EQ(p.kind, ImportKind::kJoints);
  EXPECT_EQ(p.suffixes.size(), 1u);
  p = probe("j66.npy", {40, 66});
  EXPECT_EQ(p.kind, ImportKind::kJoints);
  p = probe("jb.npy", {2, 40, 22, 3});
  EXPECT_EQ(p.kind, ImportKind::kJoints);
  EXPECT_EQ(p.suffixes.size(), 2u);
  p = probe("jt.npy", {12, 22, 3, 40});
  EXPECT_EQ(p.kind, ImportKind::kJoints);
  EXPECT_EQ(p.suffixes.size(), 12u);
  EXPECT_EQ(p.suffixes[11], "_11");
  p = probe("one.npy", {1, 40, 263});  // a batch of one keeps its index
  EXPECT_EQ(p.suffixes, (std::vector<std::string>{"_00"}));
  EXPECT_NE(error_of([&] { probe("kit.npy", {40, 251}); }).find("KIT-ML"), std::string::npos);
  EXPECT_NE(error_of([&] {
              probe("j21.npy", {40, 21, 3});
            }).find("expected 22 joints"),
            std::string::npos);
  const std::string e = error_of([&] { probe("odd.npy", {4, 5}); });
  EXPECT_NE(e.find("odd.npy"), std::string::npos) << e;
  EXPECT_NE(e.find("(N, 22, 3, T)"), std::string::npos) << e;
}

TEST(ImportArrays, NormalisedBatchedFeaturesDenormalisedCutAndDecoded) {
  // Two clips padded to 60 frames, normalised with a made-up Mean/Std pair.
  std::size_t Ta = 0, Tb = 0;
  const std::vector<float> ja = synth_joints("h3d_wave_right_hand", Ta, 41);
  const std::vector<float> jb = synth_joints("h3d_squat", Tb, 30);
  const std::vector<float> fa = encode_f(ja, Ta), fb = encode_f(jb, Tb);  // 40 and 29 rows
  const std::size_t D = 263, P = 60;
  corpus::Normalization n;
  for (std::size_t c = 0; c < D; ++c) {
    n.mean.push_back(0.01 * static_cast<double>(c % 7));
    n.std.push_back(0.5 + 0.001 * static_cast<double>(c));
  }
  std::vector<float> batch(2 * P * D, 0.f);
  auto put = [&](std::size_t i, const std::vector<float>& f) {
    for (std::size_t k = 0; k < f.size(); ++k)
      batch[i * P * D + k] = static_cast<float>((f[k] - n.mean[k % D]) / n.std[k % D]);
  };
  put(0, fa);
  put(1, fb);
  const std::string dir = test::scratch_dir();
  npy::save<float>(dir + "/gen.npy", {2, P, D}, batch.data());
  ImportClipOptions o = with_text("a person moves");
  o.denorm = n;
  o.lengths = {40, 29};
  EncodeWorkspace ws;
  const ImportedFile f = import_file(dir + "/gen.npy", "gen", o, ws);
  ASSERT_EQ(f.clips.size(), 2u);
  EXPECT_EQ(f.kind, ImportKind::kFeatures);
  EXPECT_EQ(f.clips[0].id, "gen_00");
  EXPECT_EQ(f.clips[1].id, "gen_01");
  EXPECT_EQ(f.clips[0].frames, 40u);
  EXPECT_EQ(f.clips[1].frames, 29u);
  EXPECT_EQ(f.clips[0].caption, "a person moves");
  // Joints: the decoding of the unnormalised features.
  const std::vector<float>* src[2] = {&fa, &fb};
  for (std::size_t i = 0; i < 2; ++i) {
    const ImportedClip& c = f.clips[i];
    const std::vector<double> fd(src[i]->begin(), src[i]->end());
    std::vector<double> dec(c.frames * 66);
    decode(fd.data(), c.frames, 22, dec.data());
    double worst = 0;
    for (std::size_t k = 0; k < dec.size(); ++k)
      worst = std::max(worst, std::fabs(dec[k] - static_cast<double>(c.joints[k])));
    EXPECT_LT(worst, 1e-5) << c.id;
    // Features: the encoding of the joints as stored, exactly.
    EXPECT_EQ(c.features, encode_f(c.joints, c.frames)) << c.id;
    EXPECT_EQ(c.features.size(), (c.frames - 1) * D);
  }
  // Without the pair the motion is implausible: said as warnings.
  ImportClipOptions raw = with_text("x");
  raw.lengths = {40, 29};
  const ImportedFile g = import_file(dir + "/gen.npy", "gen", raw, ws);
  EXPECT_FALSE(g.warnings.empty());
}

TEST(ImportArrays, JointLayoutsAgree) {
  std::size_t T = 0;
  const std::vector<float> j = synth_joints("h3d_raise_right_arm", T, 50);
  const std::string dir = test::scratch_dir();
  // (2, T, 22, 3): the clip and its mirror image in x.
  std::vector<float> b(2 * T * 66);
  for (std::size_t k = 0; k < T * 66; ++k) {
    b[k] = j[k];
    b[T * 66 + k] = k % 3 == 0 ? -j[k] : j[k];
  }
  npy::save<float>(dir + "/ntj.npy", {2, T, 22, 3}, b.data());
  // (2, 22, 3, T), MDM's layout.
  std::vector<float> tl(b.size());
  for (std::size_t i = 0; i < 2; ++i)
    for (std::size_t t = 0; t < T; ++t)
      for (std::size_t q = 0; q < 66; ++q) tl[(i * 66 + q) * T + t] = b[(i * T + t) * 66 + q];
  npy::save<float>(dir + "/njt.npy", {2, 22, 3, T}, tl.data());
  npy::save<float>(dir + "/single.npy", {T, 22, 3}, j.data());
  ImportClipOptions o;
  o.texts = {"first", "second"};
  o.lengths = {45};
  EncodeWorkspace ws;
  const ImportedFile a = import_file(dir + "/ntj.npy", "ntj", o, ws);
  const ImportedFile c = import_file(dir + "/njt.npy", "njt", o, ws);
  ASSERT_EQ(a.clips.size(), 2u);
  ASSERT_EQ(c.clips.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    EXPECT_EQ(a.clips[i].frames, 45u);
    EXPECT_EQ(a.clips[i].joints, c.clips[i].joints);
    EXPECT_EQ(a.clips[i].features, c.clips[i].features);
    EXPECT_EQ(std::vector<float>(b.begin() + static_cast<long>(i * T * 66),
                                 b.begin() + static_cast<long>(i * T * 66 + 45 * 66)),
              a.clips[i].joints);
  }
  EXPECT_EQ(a.clips[0].caption, "first");
  EXPECT_EQ(a.clips[1].caption, "second");
  const ImportedFile s = import_file(dir + "/single.npy", "single", with_text("one"), ws);
  ASSERT_EQ(s.clips.size(), 1u);
  EXPECT_EQ(s.clips[0].id, "single");
  EXPECT_EQ(s.clips[0].joints, j);
  EXPECT_EQ(s.clips[0].features, encode_f(j, T));
}

TEST(ImportArrays, BadOptionsAndDataNamed) {
  std::size_t T = 0;
  const std::vector<float> j = synth_joints("h3d_wave_right_hand", T, 30);
  const std::string dir = test::scratch_dir();
  npy::save<float>(dir + "/j.npy", {T, 22, 3}, j.data());
  EncodeWorkspace ws;
  auto err = [&](const ImportClipOptions& o, const std::string& file = "/j.npy") {
    return error_of([&] { import_file(dir + file, "j", o, ws); });
  };
  EXPECT_NE(err({}).find("--text"), std::string::npos);
  ImportClipOptions o = with_text("x");
  o.lengths = {31};
  EXPECT_NE(err(o).find("beyond the 30 frames"), std::string::npos) << err(o);
  o.lengths = {1};
  EXPECT_NE(err(o).find("at least 2"), std::string::npos);
  o.lengths = {10, 12};
  EXPECT_NE(err(o).find("gives 2 lengths but the file holds 1 clips"), std::string::npos);
  o = with_text("x");
  o.texts = {"a", "b", "c"};
  EXPECT_NE(err(o).find("--text is given 3 times"), std::string::npos);
  o = with_text("x");
  o.denorm = corpus::Normalization{std::vector<double>(263, 0.0), std::vector<double>(263, 1.0)};
  EXPECT_NE(err(o).find("--denorm applies to features"), std::string::npos);
  // NaN inside the kept frames fails, naming the clip and the frame; beyond them it is not read.
  std::vector<float> nan = j;
  nan[20 * 66 + 5] = std::nanf("");
  npy::save<float>(dir + "/nan.npy", {T, 22, 3}, nan.data());
  const std::string e = err(with_text("x"), "/nan.npy");
  EXPECT_NE(e.find("nan.npy: j: contains NaN (first at frame 20)"), std::string::npos) << e;
  o = with_text("x");
  o.lengths = {20};
  EXPECT_EQ(err(o, "/nan.npy"), "");
  // A frozen body (every joint at one point) cannot be encoded: the clip is named.
  const std::vector<float> zero(T * 66, 0.f);
  npy::save<float>(dir + "/zero.npy", {T, 22, 3}, zero.data());
  const std::string z = err(with_text("x"), "/zero.npy");
  EXPECT_NE(z.find("zero.npy: j: "), std::string::npos) << z;
}

TEST(ImportMdm, HandWrittenPicklesRefusedOrNamed) {
  const std::string dir = test::scratch_dir();
  EncodeWorkspace ws;
  auto err = [&](const std::string& name, const std::string& pickle) {
    write_bytes(dir + "/" + name, object_npy(pickle));
    return error_of([&] { probe_import(dir + "/" + name); });
  };
  // np.save wraps a dict in a 0-d object array: a bare dict is not what the header announces.
  std::string e = err("bare.npy", "(dp0\nS'motion'\np1\nI3\ns.");
  EXPECT_NE(e.find("bare.npy: "), std::string::npos) << e;
  // os.system: refused by name, never run.
  const std::string marker = dir + "/MARKER";
  e = err("evil.npy", "cos\nsystem\n(S'touch " + marker + "'\ntR.");
  EXPECT_NE(e.find("os.system"), std::string::npos) << e;
  EXPECT_FALSE(fs::exists(marker));
  // Truncated.
  e = err("cut.npy", "(dp0\nS'motion'\np1\n");
  EXPECT_NE(e.find("cut.npy"), std::string::npos) << e;
}

TEST(ImportMdm, NumpyWrittenResultsInMdmOrder) {
  if (!have_numpy()) GTEST_SKIP() << "Debian's python3-numpy is not installed: test skipped";
  std::size_t T0 = 0, T1 = 0;
  const std::vector<float> a = synth_joints("h3d_wave_right_hand", T0, 40);
  const std::vector<float> b = synth_joints("h3d_squat", T1, 40);
  const std::string dir = test::scratch_dir();
  npy::save<float>(dir + "/a.npy", {40, 22, 3}, a.data());
  npy::save<float>(dir + "/b.npy", {40, 22, 3}, b.data());
  // num_samples 2, num_repetitions 2: entry rep * 2 + sample. Entries: 0 = s0r0 (a, 40 frames),
  // 1 = s1r0 (b, 35), 2 = s0r1 (b, 30), 3 = s1r1 (a, 25); T padded to 48 by repeating the last
  // frame.
  const std::string py =
      "import numpy as np\n"
      "d='" +
      dir +
      "'\n"
      "a=np.load(d+'/a.npy'); b=np.load(d+'/b.npy')\n"
      "src=[a,b,b,a]; L=[40,35,30,25]\n"
      "m=np.zeros((4,22,3,48),np.float32)\n"
      "for i in range(4):\n"
      "  c=src[i][:L[i]]; c=np.concatenate([c,np.repeat(c[-1:],48-L[i],0)])\n"
      "  m[i]=c.transpose(1,2,0)\n"
      "np.save(d+'/results.npy',{'motion':m,'text':['s zero','s one','s zero','s one'],"
      "'lengths':np.array(L),'num_samples':2,'num_repetitions':2})\n";
  write_bytes(dir + "/make.py", py);
  std::string out;
  ASSERT_EQ(test::run("/usr/bin/python3 " + dir + "/make.py", &out), 0) << out;
  const ImportProbe p = probe_import(dir + "/results.npy");
  EXPECT_EQ(p.kind, ImportKind::kMdmResults);
  EXPECT_EQ(p.suffixes, (std::vector<std::string>{"_sample00_rep00", "_sample00_rep01",
                                                  "_sample01_rep00", "_sample01_rep01"}));
  EncodeWorkspace ws;
  const ImportedFile f = import_file(dir + "/results.npy", "results", {}, ws);
  ASSERT_EQ(f.clips.size(), 4u);
  const std::size_t len[4] = {40, 30, 35, 25};  // output order: s0r0, s0r1, s1r0, s1r1
  const std::vector<float>* src[4] = {&a, &b, &b, &a};
  const char* cap[4] = {"s zero", "s zero", "s one", "s one"};
  for (std::size_t k = 0; k < 4; ++k) {
    const ImportedClip& c = f.clips[k];
    EXPECT_EQ(c.id, "results" + p.suffixes[k]);
    EXPECT_EQ(c.frames, len[k]);
    EXPECT_EQ(c.caption, cap[k]);
    EXPECT_EQ(c.joints,
              std::vector<float>(src[k]->begin(), src[k]->begin() + static_cast<long>(len[k] * 66)))
        << c.id;
    EXPECT_EQ(c.features, encode_f(c.joints, c.frames)) << c.id;
  }
  // --denorm is refused for MDM's (decoded) motion; --lengths is ignored with a warning.
  ImportClipOptions o;
  o.denorm = corpus::Normalization{std::vector<double>(263, 0.0), std::vector<double>(263, 1.0)};
  EXPECT_NE(error_of([&] { import_file(dir + "/results.npy", "r", o, ws); }).find("--denorm"),
            std::string::npos);
  o = {};
  o.lengths = {10};
  const ImportedFile g = import_file(dir + "/results.npy", "r", o, ws);
  EXPECT_EQ(g.clips[0].frames, 40u);
  ASSERT_EQ(g.warnings.size(), 1u);
  EXPECT_NE(g.warnings[0].find("--lengths ignored"), std::string::npos);

  // Bad keys named: lengths beyond T or below 2, a NaN, counts that disagree, missing keys, other
  // types. All written by one script (numpy's import is slow).
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"long",
       "{'motion':m,'text':['a','b'],'lengths':np.array([48,49]),'num_samples':2,"
       "'num_repetitions':1}"},
      {"short",
       "{'motion':m,'text':['a','b'],'lengths':[1,3],'num_samples':2,'num_repetitions':1}"},
      {"nan",
       "{'motion':mn,'text':['a','b'],'lengths':[48,48],'num_samples':1,'num_repetitions':2}"},
      {"count",
       "{'motion':m,'text':['a','b'],'lengths':[4,4],'num_samples':3,'num_repetitions':1}"},
      {"nomotion", "{'text':['a','b'],'lengths':[4,4],'num_samples':2,'num_repetitions':1}"},
      {"intmotion",
       "{'motion':3,'text':['a','b'],'lengths':[4,4],'num_samples':2,"
       "'num_repetitions':1}"},
      {"list", "np.array(['a', 3], dtype=object)"},
      {"norep", "{'motion':m,'text':['a','b'],'lengths':[4,4],'num_samples':2}"},
      {"notext", "{'motion':m,'lengths':[4,4],'num_samples':2,'num_repetitions':1}"},
      {"shape",
       "{'motion':m[:, :21],'text':['a','b'],'lengths':[4,4],'num_samples':2,"
       "'num_repetitions':1}"},
      {"texts", "{'motion':m,'text':['a'],'lengths':[4,4],'num_samples':2,'num_repetitions':1}"},
      {"empty",
       "{'motion':m,'text':['', 'b'],'lengths':[4,4],'num_samples':2,'num_repetitions':1}"},
  };
  std::string script = "import numpy as np\na=np.load('" + dir +
                       "/a.npy')\n"
                       "c=np.concatenate([a,np.repeat(a[-1:],8,0)]).transpose(1,2,0)\n"
                       "m=np.stack([c,c]).astype(np.float32)\n"
                       "mn=m.copy(); mn[1,4,2,7]=np.nan\n";
  for (const auto& [name, value] : cases)
    script += "np.save('" + dir + "/" + name + ".npy', " + value + ")\n";
  write_bytes(dir + "/bad.py", script);
  std::string o2;
  ASSERT_EQ(test::run("/usr/bin/python3 " + dir + "/bad.py", &o2), 0) << o2;
  auto bad = [&](const std::string& name) {
    return error_of([&] { import_file(dir + "/" + name + ".npy", "x", with_text("t"), ws); });
  };
  std::string e = bad("long");
  EXPECT_NE(e.find("long.npy: key 'lengths': entry 1 is 49 frames, beyond the 48"),
            std::string::npos)
      << e;
  e = bad("short");
  EXPECT_NE(e.find("key 'lengths': entry 0 is 1 frames"), std::string::npos) << e;
  e = bad("nan");
  EXPECT_NE(e.find("key 'motion': entry 1 (sample 0, repetition 1) contains NaN at frame 7"),
            std::string::npos)
      << e;
  e = bad("count");
  EXPECT_NE(e.find("'num_samples' (3) x 'num_repetitions' (1) = 3"), std::string::npos) << e;
  e = bad("nomotion");
  EXPECT_NE(e.find("nomotion.npy: key 'motion' is missing"), std::string::npos) << e;
  e = bad("intmotion");
  EXPECT_NE(e.find("key 'motion': expected a float array"), std::string::npos) << e;
  e = bad("list");
  EXPECT_NE(e.find("expected a dict"), std::string::npos) << e;
  e = bad("norep");
  EXPECT_NE(e.find("key 'num_repetitions' is missing"), std::string::npos) << e;
  e = bad("notext");
  EXPECT_NE(e.find("notext.npy: key 'text' is missing"), std::string::npos) << e;
  e = bad("shape");
  EXPECT_NE(e.find("21 joints (KIT-ML)"), std::string::npos) << e;
  e = bad("texts");
  EXPECT_NE(e.find("key 'text' has 1 entries"), std::string::npos) << e;
  // An empty text takes --text; without it the entry is named.
  const ImportedFile h = import_file(dir + "/empty.npy", "x", with_text("given"), ws);
  EXPECT_EQ(h.clips[0].caption, "given");
  EXPECT_EQ(h.clips[1].caption, "b");
  e = error_of([&] { import_file(dir + "/empty.npy", "x", {}, ws); });
  EXPECT_NE(e.find("key 'text': entry 0 is empty"), std::string::npos) << e;
}

TEST(ImportRun, CollisionsFailuresAndAllTxt) {
  std::size_t T = 0;
  const std::vector<float> j = synth_joints("h3d_wave_right_hand", T, 30);
  const std::string dir = test::scratch_dir();
  npy::save<float>(dir + "/in/a/clip.npy", {T, 22, 3}, j.data());
  npy::save<float>(dir + "/in/b/clip.npy", {T, 22, 3}, j.data());
  write_bytes(dir + "/in/c/garbage.npy", "not a numpy file at all");
  write_bytes(dir + "/in/c/evil.npy", object_npy("cos\nsystem\n(S'true'\ntR."));
  const std::string out = dir + "/out";
  write_bytes(out + "/all.txt", "earlier\nclip\n");
  ImportJob job;
  job.inputs = {dir + "/in"};
  job.output = out;
  job.quiet = true;
  job.threads = 2;
  job.clip.texts = {"a person waves"};
  job.summary_path = dir + "/summary.json";
  const std::vector<std::string> inputs = plan_import(job);
  ASSERT_EQ(inputs.size(), 4u);
  const batch::Summary s = run_import(job, inputs);
  EXPECT_EQ(s.count(batch::Result::Status::kOk), 2u);
  EXPECT_EQ(s.count(batch::Result::Status::kFailed), 2u);
  // in/a/clip.npy keeps "clip"; in/b/clip.npy becomes "clip-2", said as a warning.
  for (const auto& r : s.results) {
    if (r.input.find("/b/") != std::string::npos) {
      ASSERT_EQ(r.warnings.size(), 1u);
      EXPECT_NE(r.warnings[0].find("stem clip-2"), std::string::npos) << r.warnings[0];
    }
    if (r.input.find("evil") != std::string::npos) {
      EXPECT_NE(r.error.find("os.system"), std::string::npos) << r.error;
    }
    if (r.input.find("garbage") != std::string::npos) {
      EXPECT_NE(r.error, "");
    }
  }
  for (const char* id : {"clip", "clip-2"}) {
    EXPECT_TRUE(fs::exists(out + "/new_joints/" + id + ".npy")) << id;
    EXPECT_TRUE(fs::exists(out + "/new_joint_vecs/" + id + ".npy")) << id;
    const auto caps = corpus::read_captions(out + "/texts/" + id + ".txt");
    ASSERT_EQ(caps.size(), 1u);
    EXPECT_EQ(caps[0].text, "a person waves");
    EXPECT_TRUE(caps[0].tokens.empty());
  }
  EXPECT_EQ(files::read_text(out + "/texts/clip.txt"), "a person waves##0.0#0.0\n");
  EXPECT_FALSE(fs::exists(out + "/new_joints/garbage.npy"));
  EXPECT_FALSE(fs::exists(out + "/new_joints/evil.npy"));
  EXPECT_EQ(corpus::read_id_list(out + "/all.txt"),
            (std::vector<std::string>{"earlier", "clip", "clip-2"}));
  const std::string js = files::read_text(dir + "/summary.json");
  EXPECT_NE(js.find("\"clips\""), std::string::npos);
  EXPECT_NE(js.find("\"clip-2\""), std::string::npos);
  // A second run with --skip-existing skips the imported ones.
  job.skip_existing = true;
  const batch::Summary s2 = run_import(job, inputs);
  EXPECT_EQ(s2.count(batch::Result::Status::kSkipped), 2u);
}
