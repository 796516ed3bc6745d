// h3d import: generator outputs (MDM's results.npy, feature and joint arrays) -> a HumanML3D root.

#include "converters/import_job.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <new>
#include <optional>
#include <set>

#include <nlohmann/json.hpp>

#include "converters/convert_job.hpp"
#include "converters/motion_ops.hpp"
#include "converters/plausibility.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"
#include "formats/pickle.hpp"

namespace fs = std::filesystem;

namespace h3d::converters {

namespace {

constexpr std::size_t kJoints = 22;
constexpr std::size_t kRow = kJoints * 3;

std::string num(std::size_t v) {
  return std::to_string(v);
}

std::string two_digits(std::size_t v, std::size_t width) {
  std::string s = std::to_string(v);
  if (s.size() < width) s.insert(0, width - s.size(), '0');
  return s;
}

std::size_t digits_for(std::size_t n) {  // width of the largest index of n clips, at least 2
  std::size_t w = 1;
  for (std::size_t v = n > 0 ? n - 1 : 0; v >= 10; v /= 10) ++w;
  return std::max<std::size_t>(w, 2);
}

// --- What the file is -----------------------------------------------------------------------

// True when the file is a .npy whose dtype is Python objects ('|O': np.save of a dict or a list
// with allow_pickle). Anything unreadable is left to the reader that follows (and its message).
bool is_object_npy(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return false;
  char pre[12] = {};
  f.read(pre, sizeof pre);
  if (f.gcount() < 10 || std::memcmp(pre, "\x93NUMPY", 6) != 0) return false;
  const unsigned char major = static_cast<unsigned char>(pre[6]);
  std::size_t len = 0, start = 10;
  if (major == 1) {
    len = static_cast<unsigned char>(pre[8]) |
          (static_cast<std::size_t>(static_cast<unsigned char>(pre[9])) << 8);
  } else if (f.gcount() == 12) {
    for (int k = 3; k >= 0; --k) len = (len << 8) | static_cast<unsigned char>(pre[8 + k]);
    start = 12;
  } else {
    return false;
  }
  if (len > (1u << 20)) return false;
  std::string header(len, '\0');
  f.seekg(static_cast<std::streamoff>(start));
  f.read(header.data(), static_cast<std::streamsize>(len));
  header.resize(static_cast<std::size_t>(f.gcount()));
  const auto key = header.find("'descr'");
  if (key == std::string::npos) return false;
  const auto q1 = header.find_first_of("'\"", header.find(':', key));
  if (q1 == std::string::npos) return false;
  const auto q2 = header.find(header[q1], q1 + 1);
  if (q2 == std::string::npos) return false;
  std::string d = header.substr(q1 + 1, q2 - q1 - 1);
  while (!d.empty() && (d[0] == '|' || d[0] == '<' || d[0] == '>' || d[0] == '=')) d.erase(0, 1);
  return !d.empty() && d[0] == 'O';
}

// How a numeric array holds its clips.
struct ArrayLayout {
  ImportKind kind = ImportKind::kJoints;
  bool batched = false;
  bool time_last = false;                        // (N, 22, 3, T)
  std::size_t clips = 1, frames = 0, width = 0;  // width: values per frame (263 or 66)
};

const char* kShapesExpected =
    "expected (T, 263) or (N, T, 263) features, or (T, 22, 3), (T, 66), (N, T, 22, 3) or "
    "(N, 22, 3, T) joints";

ArrayLayout array_layout(const std::vector<std::size_t>& shape_in) {
  std::vector<std::size_t> s = shape_in;
  // Leading dimensions of size 1 beyond what a batch has are dropped (a batch of one batch).
  auto too_deep = [&] {
    if (s.empty()) return false;
    const bool feat = joints_for_dim(s.back()) != 0;
    return s.size() > (feat ? 3u : 4u);
  };
  while (too_deep() && s.front() == 1) s.erase(s.begin());
  ArrayLayout L;
  std::vector<std::size_t> clip;  // the shape of one clip, for classify()
  auto bad = [&] {
    return Error(std::string(kShapesExpected) + ", got shape " + npy::shape_str(shape_in));
  };
  if (s.size() == 2) {
    clip = s;
  } else if (s.size() == 3 && s[2] == 3) {
    clip = s;
  } else if (s.size() == 3) {
    L.batched = true;
    L.clips = s[0];
    clip = {s[1], s[2]};
  } else if (s.size() == 4) {
    L.batched = true;
    L.clips = s[0];
    if (s[2] == kJoints && s[3] == 3) {  // (N, T, 22, 3)
      clip = {s[1], s[2], 3};
    } else if (s[1] == kJoints && s[2] == 3) {  // (N, 22, 3, T), as MDM's motion
      L.time_last = true;
      clip = {s[3], s[1], 3};
    } else if (s[3] == 3) {  // (N, T, J, 3): the joint count is refused below
      clip = {s[1], s[2], 3};
    } else if (s[2] == 3) {  // (N, J, 3, T)
      L.time_last = true;
      clip = {s[3], s[1], 3};
    } else {
      throw bad();
    }
  } else {
    throw bad();
  }
  ClipShape cs;
  try {
    cs = classify(clip);
  } catch (const Error&) {
    throw bad();
  }
  L.kind = cs.features ? ImportKind::kFeatures : ImportKind::kJoints;
  L.frames = cs.frames;
  if (cs.features && cs.joints != kJoints)
    throw Error("holds features of " + num(cs.joints) + " joints (" + npy::shape_str(shape_in) +
                (cs.joints == 21 ? ", KIT-ML" : "") +
                "): only the 22-joint HumanML3D skeleton is known");
  if (!cs.features && cs.joints != kJoints)
    throw Error("expected 22 joints (HumanML3D skeleton), got " + num(cs.joints) + " in shape " +
                npy::shape_str(shape_in));
  L.width = cs.features ? feature_dim(kJoints) : kRow;
  if (L.clips == 0) throw Error("holds no clip (shape " + npy::shape_str(shape_in) + ")");
  if (L.frames == 0) throw Error("empty clips (0 frames, shape " + npy::shape_str(shape_in) + ")");
  return L;
}

std::vector<std::string> array_suffixes(const ArrayLayout& L) {
  if (!L.batched) return {""};
  std::vector<std::string> out;
  const std::size_t w = digits_for(L.clips);
  for (std::size_t i = 0; i < L.clips; ++i) out.push_back("_" + two_digits(i, w));
  return out;
}

// --- MDM's results.npy ----------------------------------------------------------------------

struct MdmResults {
  std::size_t n = 0, samples = 0, reps = 0, frames = 0;
  bool time_last = true;       // (N, 22, 3, T) as MDM writes it; else (N, T, 22, 3)
  std::vector<double> motion;  // as stored, C order
  std::vector<std::string> text;
  std::vector<std::size_t> lengths;

  // Index into `motion` of clip i's frame t, joint j, coordinate c.
  std::size_t at(std::size_t i, std::size_t t, std::size_t j, std::size_t c) const {
    return time_last ? ((i * kJoints + j) * 3 + c) * frames + t
                     : ((i * frames + t) * kJoints + j) * 3 + c;
  }
  // Output order: samples major, then repetitions; MDM stores repetitions major
  // (index rep * num_samples + sample, as its sample/generate.py reads them back).
  std::size_t index(std::size_t sample, std::size_t rep) const { return rep * samples + sample; }
};

const char* kMdmKeys =
    "MDM's results.npy holds motion, text, lengths, num_samples, num_repetitions";

std::size_t positive_int(const pickle::Value& root, const std::string& path,
                         const std::string& key) {
  const pickle::Value* v = root.get(key);
  if (!v) throw Error(path, "key '" + key + "' is missing (" + kMdmKeys + ")");
  const double d = v->number(path, "key '" + key + "'");
  if (!(d >= 1) || d != std::floor(d) || d > 1e9)
    throw Error(path, "key '" + key + "' must be a positive integer, got " + std::to_string(d));
  return static_cast<std::size_t>(d);
}

MdmResults read_mdm(const std::string& path) {
  const pickle::ValuePtr rootp = pickle::load_object_npy(path);
  const pickle::Value& root = *rootp;
  using T = pickle::Value::Type;
  if (root.type != T::kDict)
    throw Error(path, std::string("expected a dict (") + kMdmKeys + "), got a " + root.type_name());
  MdmResults r;
  // motion
  const pickle::Value* m = root.get("motion");
  if (!m) throw Error(path, std::string("key 'motion' is missing (") + kMdmKeys + ")");
  if (m->type != T::kArray || !m->array || m->array->is_object)
    throw Error(path, std::string("key 'motion': expected a float array (N, 22, 3, T), got a ") +
                          (m->type == T::kArray ? "object array" : m->type_name()));
  const pickle::NdArray& a = *m->array;
  if (a.dtype.kind != npy::Kind::kFloat)
    throw Error(path, "key 'motion': expected float values, got " + a.dtype.name());
  const auto& s = a.shape;
  if (s.size() == 4 && s[1] == kJoints && s[2] == 3) {
    r.time_last = true;
    r.frames = s[3];
  } else if (s.size() == 4 && s[2] == kJoints && s[3] == 3) {
    r.time_last = false;
    r.frames = s[1];
  } else if (s.size() == 4 && (s[2] == 3 || s[3] == 3)) {
    const std::size_t j = s[2] == 3 ? s[1] : s[2];
    throw Error(path, "key 'motion': shape " + npy::shape_str(s) + " holds " + num(j) + " joints" +
                          (j == 21 ? " (KIT-ML)" : "") +
                          ": only the 22-joint HumanML3D skeleton is known");
  } else {
    throw Error(path, "key 'motion': expected shape (N, 22, 3, T), got " + npy::shape_str(s));
  }
  r.n = s[0];
  if (r.n == 0) throw Error(path, "key 'motion' holds no clip (shape " + npy::shape_str(s) + ")");
  if (r.frames < 2)
    throw Error(path, "key 'motion': clips of " + num(r.frames) + " frames (shape " +
                          npy::shape_str(s) + "); a clip needs at least 2");
  r.motion = a.to_doubles(path);
  // num_samples, num_repetitions
  r.samples = positive_int(root, path, "num_samples");
  r.reps = positive_int(root, path, "num_repetitions");
  if (r.samples * r.reps != r.n)
    throw Error(path, "keys 'num_samples' (" + num(r.samples) + ") x 'num_repetitions' (" +
                          num(r.reps) + ") = " + num(r.samples * r.reps) + ", but 'motion' holds " +
                          num(r.n) + " clips");
  // text
  const pickle::Value* tx = root.get("text");
  if (!tx) throw Error(path, std::string("key 'text' is missing (") + kMdmKeys + ")");
  std::vector<pickle::ValuePtr> items;
  if (tx->type == T::kList || tx->type == T::kTuple) {
    items = tx->items;
  } else if (tx->type == T::kArray && tx->array && tx->array->is_object &&
             tx->array->shape.size() == 1) {
    items = tx->array->objects;
  } else {
    throw Error(path, std::string("key 'text': expected a list of str, got a ") + tx->type_name());
  }
  if (items.size() != r.n)
    throw Error(path, "key 'text' has " + num(items.size()) + " entries but 'motion' holds " +
                          num(r.n) + " clips");
  for (std::size_t i = 0; i < items.size(); ++i) {
    if (!items[i] || items[i]->type != T::kStr)
      throw Error(path, "key 'text': entry " + num(i) + " is a " +
                            (items[i] ? items[i]->type_name() : "null") + ", expected a str");
    r.text.push_back(items[i]->s);
  }
  // lengths
  const pickle::Value* ln = root.get("lengths");
  if (!ln) throw Error(path, std::string("key 'lengths' is missing (") + kMdmKeys + ")");
  std::vector<double> lv;
  if (ln->type == T::kArray && ln->array && !ln->array->is_object) {
    if (ln->array->shape.size() != 1)
      throw Error(path,
                  "key 'lengths': expected shape (N,), got " + npy::shape_str(ln->array->shape));
    lv = ln->array->to_doubles(path);
  } else if (ln->type == T::kList || ln->type == T::kTuple) {
    for (std::size_t i = 0; i < ln->items.size(); ++i) {
      const pickle::Value* e = ln->items[i].get();
      if (!e || (e->type != T::kInt && e->type != T::kFloat))
        throw Error(path, "key 'lengths': entry " + num(i) + " is not a number");
      lv.push_back(e->type == T::kInt ? static_cast<double>(e->i) : e->f);
    }
  } else {
    throw Error(path, std::string("key 'lengths': expected an integer array (N,), got a ") +
                          ln->type_name());
  }
  if (lv.size() != r.n)
    throw Error(path, "key 'lengths' has " + num(lv.size()) + " entries but 'motion' holds " +
                          num(r.n) + " clips");
  for (std::size_t i = 0; i < lv.size(); ++i) {
    const double v = lv[i];
    if (!(v == std::floor(v)))
      throw Error(path, "key 'lengths': entry " + num(i) + " is not an integer");
    if (v < 2)
      throw Error(path, "key 'lengths': entry " + num(i) + " is " +
                            std::to_string(static_cast<long>(v)) +
                            " frames; a clip needs at least 2");
    if (v > static_cast<double>(r.frames))
      throw Error(path, "key 'lengths': entry " + num(i) + " is " +
                            std::to_string(static_cast<long>(v)) + " frames, beyond the " +
                            num(r.frames) + " frames of 'motion'");
    r.lengths.push_back(static_cast<std::size_t>(v));
  }
  // Finite within each clip's length (MDM pads every clip to T frames).
  for (std::size_t i = 0; i < r.n; ++i)
    for (std::size_t t = 0; t < r.lengths[i]; ++t)
      for (std::size_t j = 0; j < kJoints; ++j)
        for (std::size_t c = 0; c < 3; ++c) {
          const double v = r.motion[r.at(i, t, j, c)];
          if (!std::isfinite(v))
            throw Error(path, "key 'motion': entry " + num(i) + " (sample " + num(i % r.samples) +
                                  ", repetition " + num(i / r.samples) + ") contains " +
                                  (std::isnan(v) ? "NaN" : "infinity") + " at frame " + num(t));
        }
  return r;
}

std::vector<std::string> mdm_suffixes(const MdmResults& r) {
  std::vector<std::string> out;
  const std::size_t ws = digits_for(r.samples), wr = digits_for(r.reps);
  for (std::size_t s = 0; s < r.samples; ++s)
    for (std::size_t k = 0; k < r.reps; ++k)
      out.push_back("_sample" + two_digits(s, ws) + "_rep" + two_digits(k, wr));
  return out;
}

// --- Per clip -------------------------------------------------------------------------------

// One caption line's text: no line breaks, tabs or '#' (the field separator), trimmed.
std::string clean_caption(const std::string& raw) {
  std::string s = raw;
  for (char& c : s)
    if (c == '\n' || c == '\r' || c == '\t' || c == '#') c = ' ';
  const auto a = s.find_first_not_of(' ');
  if (a == std::string::npos) return "";
  const auto b = s.find_last_not_of(' ');
  return s.substr(a, b - a + 1);
}

// Encodes the float32 joints of `clip` (as written, so that the features are what `h3d convert
// --to features` makes of the file) and fills its features.
void encode_clip(ImportedClip& clip, const ImportClipOptions& opt, EncodeWorkspace& ws,
                 const std::string& path) {
  const Skeleton& sk = Skeleton::humanml3d();
  const std::size_t T = clip.frames;
  std::vector<double> j(clip.joints.begin(), clip.joints.end());
  std::vector<double> f((T - 1) * feature_dim(kJoints));
  try {
    encode(j.data(), T, sk, opt.encode, ws, f.data());
  } catch (const Error& e) {
    throw Error(path, clip.id + ": " + e.problem());
  }
  clip.features.resize(f.size());
  for (std::size_t k = 0; k < f.size(); ++k) clip.features[k] = static_cast<float>(f[k]);
}

std::string caption_for(const std::string& path, const ImportClipOptions& opt, std::size_t index,
                        std::size_t count, const std::string& what) {
  if (opt.texts.empty())
    throw Error(path, what +
                          ": give the caption with --text \"...\" (once for every clip, or once "
                          "per clip)");
  if (opt.texts.size() == 1) return clean_caption(opt.texts[0]);
  if (opt.texts.size() == count) return clean_caption(opt.texts[index]);
  throw Error(path, "--text is given " + num(opt.texts.size()) + " times but the file has " +
                        num(count) + (count == 1 ? " clip" : " clips") +
                        ": give it once, or once per clip");
}

}  // namespace

const char* kind_name(ImportKind k) {
  switch (k) {
    case ImportKind::kMdmResults:
      return "MDM results";
    case ImportKind::kFeatures:
      return "features";
    default:
      return "joints";
  }
}

std::vector<std::size_t> parse_lengths(const std::string& spec) {
  const bool list = !spec.empty() && spec.find_first_not_of("0123456789, ") == std::string::npos &&
                    !files::exists(spec);
  std::vector<double> values;
  std::string source = "--lengths";
  if (list) {
    std::size_t pos = 0;
    while (pos <= spec.size()) {
      auto comma = spec.find(',', pos);
      if (comma == std::string::npos) comma = spec.size();
      std::string item = spec.substr(pos, comma - pos);
      item.erase(0, item.find_first_not_of(' '));
      item.erase(item.find_last_not_of(' ') + 1);
      if (item.empty())
        throw Error("--lengths: an empty entry in '" + spec + "' (expected N,N,... or a file)");
      if (item.find_first_not_of("0123456789") != std::string::npos || item.size() > 9)
        throw Error("--lengths: '" + item + "' is not a frame count (expected N,N,... or a file)");
      values.push_back(std::stod(item));
      pos = comma + 1;
    }
  } else {
    source = spec;
    if (!files::exists(spec))
      throw Error(spec, "no such file (--lengths takes N,N,... or a .npy/.txt file of integers)");
    const std::string ext = fs::path(spec).extension().string();
    if (ext == ".npy") {
      const npy::Array<double> a = npy::load<double>(spec);
      if (a.rank() > 1)
        throw Error(spec,
                    "expected a 1-d array of lengths (N,), got shape " + npy::shape_str(a.shape));
      values = a.data;
    } else {
      const std::string text = files::read_text(spec);
      std::size_t pos = 0;
      while (pos < text.size()) {
        const auto a = text.find_first_not_of(" \t\r\n,", pos);
        if (a == std::string::npos) break;
        auto b = text.find_first_of(" \t\r\n,", a);
        if (b == std::string::npos) b = text.size();
        const std::string item = text.substr(a, b - a);
        if (item.find_first_not_of("0123456789") != std::string::npos || item.size() > 9)
          throw Error(spec, "'" + item + "' is not a frame count (expected integers)");
        values.push_back(std::stod(item));
        pos = b;
      }
    }
  }
  if (values.empty()) throw Error(source, "no lengths given");
  std::vector<std::size_t> out;
  for (std::size_t i = 0; i < values.size(); ++i) {
    const double v = values[i];
    if (!std::isfinite(v) || v != std::floor(v) || v < 0 || v > 1e9)
      throw Error(source, "entry " + num(i) + " is not a frame count");
    out.push_back(static_cast<std::size_t>(v));
  }
  return out;
}

std::string import_stem(const std::string& path) {
  std::string s = files::stem(path);
  for (char& c : s) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '-' || c == '_';
    if (!ok) c = '_';
  }
  if (!s.empty() && s[0] == '.') s[0] = '_';  // a hidden name would be skipped by readers
  return s.empty() ? "clip" : s;
}

ImportProbe probe_import(const std::string& path) {
  ImportProbe p;
  if (is_object_npy(path)) {
    p.kind = ImportKind::kMdmResults;
    p.suffixes = mdm_suffixes(read_mdm(path));
    return p;
  }
  const npy::Header h = npy::load_header(path);
  try {
    const ArrayLayout L = array_layout(h.shape);
    p.kind = L.kind;
    p.suffixes = array_suffixes(L);
  } catch (const Error& e) {
    throw Error(path, e.problem());
  }
  return p;
}

ImportedFile import_file(const std::string& path, const std::string& stem,
                         const ImportClipOptions& opt, EncodeWorkspace& ws) {
  ImportedFile out;
  if (is_object_npy(path)) {
    out.kind = ImportKind::kMdmResults;
    const MdmResults r = read_mdm(path);
    if (opt.denorm)
      throw Error(path,
                  "--denorm applies to features, but this file holds joints (MDM's "
                  "results.npy is already decoded)");
    if (!opt.lengths.empty())
      out.warnings.push_back("--lengths ignored: the file carries its own (key 'lengths')");
    const std::vector<std::string> suffixes = mdm_suffixes(r);
    std::size_t k = 0;
    for (std::size_t s = 0; s < r.samples; ++s)
      for (std::size_t rep = 0; rep < r.reps; ++rep, ++k) {
        const std::size_t i = r.index(s, rep);
        ImportedClip c;
        c.id = stem + suffixes[k];
        c.frames = r.lengths[i];
        c.joints.resize(c.frames * kRow);
        for (std::size_t t = 0; t < c.frames; ++t)
          for (std::size_t j = 0; j < kJoints; ++j)
            for (std::size_t d = 0; d < 3; ++d)
              c.joints[(t * kJoints + j) * 3 + d] = static_cast<float>(r.motion[r.at(i, t, j, d)]);
        c.caption = clean_caption(r.text[i]);
        if (c.caption.empty()) {
          // --text per sample (shared by its repetitions), or per entry.
          const std::size_t count = opt.texts.size() == r.n ? r.n : r.samples;
          c.caption = caption_for(path, opt, count == r.n ? i : s, count,
                                  "key 'text': entry " + num(i) + " is empty");
        }
        encode_clip(c, opt, ws, path);
        out.clips.push_back(std::move(c));
      }
    return out;
  }

  npy::Array<double> a;
  std::vector<char> scratch;
  npy::load(path, a, scratch);
  ArrayLayout L;
  try {
    L = array_layout(a.shape);
  } catch (const Error& e) {
    throw Error(path, e.problem());
  }
  out.kind = L.kind;
  const bool features = L.kind == ImportKind::kFeatures;
  if (!features && opt.denorm)
    throw Error(path, "--denorm applies to features, but this file holds joints");
  if (!opt.lengths.empty() && opt.lengths.size() != 1 && opt.lengths.size() != L.clips)
    throw Error(path, "--lengths gives " + num(opt.lengths.size()) +
                          " lengths but the file holds " + num(L.clips) +
                          " clips (give one for all, or one per clip)");
  if (opt.lengths.empty() && L.batched && L.frames == 196)
    out.warnings.push_back(
        "no --lengths: all 196 frames of each clip kept (generators pad their "
        "outputs to 196 frames)");
  const std::vector<std::string> suffixes = array_suffixes(L);
  const Skeleton& sk = Skeleton::humanml3d();
  std::vector<double> buf, joints;
  for (std::size_t i = 0; i < L.clips; ++i) {
    ImportedClip c;
    c.id = stem + suffixes[i];
    std::size_t T = L.frames;
    if (!opt.lengths.empty()) {
      T = opt.lengths.size() == 1 ? opt.lengths[0] : opt.lengths[i];
      if (T < 2)
        throw Error(path,
                    c.id + ": --lengths gives " + num(T) + " frames; a clip needs at least 2");
      if (T > L.frames)
        throw Error(path, c.id + ": --lengths gives " + num(T) + " frames, beyond the " +
                              num(L.frames) + " frames of the array");
    } else if (T < 2) {
      throw Error(path, c.id + ": " + num(T) + " frame; a clip needs at least 2");
    }
    c.frames = T;
    // The clip's first T frames, row-major (T, width).
    buf.resize(T * L.width);
    if (L.time_last) {
      for (std::size_t t = 0; t < T; ++t)
        for (std::size_t j = 0; j < kJoints; ++j)
          for (std::size_t d = 0; d < 3; ++d)
            buf[(t * kJoints + j) * 3 + d] = a.data[((i * kJoints + j) * 3 + d) * L.frames + t];
    } else {
      const double* src = a.data.data() + i * L.frames * L.width;
      std::copy(src, src + T * L.width, buf.begin());
    }
    for (std::size_t k = 0; k < buf.size(); ++k)
      if (!std::isfinite(buf[k]))
        throw Error(path, c.id + ": contains " + (std::isnan(buf[k]) ? "NaN" : "infinity") +
                              " (first at frame " + num(k / L.width) + ")");
    if (features) {
      if (opt.denorm) {
        try {
          denormalize(buf.data(), T, L.width, *opt.denorm);
        } catch (const Error& e) {
          throw Error(path, "--denorm: " + e.problem());
        }
      }
      joints.resize(T * kRow);
      decode(buf.data(), T, kJoints, joints.data());
      if (opt.check_plausibility)
        for (const std::string& w : plausibility_warnings(joints.data(), T, sk))
          out.warnings.push_back(c.id + ": " + w);
      c.joints.resize(joints.size());
      for (std::size_t k = 0; k < joints.size(); ++k) c.joints[k] = static_cast<float>(joints[k]);
    } else {
      c.joints.resize(T * kRow);
      for (std::size_t k = 0; k < c.joints.size(); ++k) c.joints[k] = static_cast<float>(buf[k]);
    }
    c.caption =
        caption_for(path, opt, i, L.clips,
                    std::string("the file holds ") + kind_name(L.kind) + ", without captions");
    if (c.caption.empty()) throw Error(path, "--text: an empty caption");
    encode_clip(c, opt, ws, path);
    out.clips.push_back(std::move(c));
  }
  return out;
}

std::vector<std::string> plan_import(const ImportJob& job) {
  std::vector<std::string> out;
  std::set<std::string> seen;
  auto add = [&](const std::string& f) {
    std::error_code ec;
    const std::string key = fs::weakly_canonical(f, ec).string();
    if (seen.insert(ec ? f : key).second) out.push_back(f);
  };
  for (const std::string& in : job.inputs) {
    if (!files::exists(in)) throw Error(in, "no such file or folder");
    if (files::is_directory(in)) {
      for (const std::string& f : files::find_below(in, ".npy")) add(f);
    } else {
      add(in);
    }
  }
  return out;
}

namespace {

struct ClipPaths {
  std::string text, joints, features;
};

ClipPaths paths_of(const std::string& out, const std::string& id) {
  const fs::path o(out);
  return {(o / corpus::kTextDir / (id + ".txt")).string(),
          (o / corpus::kJointDir / (id + ".npy")).string(),
          (o / corpus::kFeatureDir / (id + ".npy")).string()};
}

// Writes every clip of an input (caption, joints, then features: the features' presence means
// the clip is complete); on any failure removes what it wrote, so that a failed input leaves no
// file.
void write_clips(const ImportedFile& f, const ImportJob& job) {
  std::vector<std::string> written;
  try {
    std::string image;
    for (const ImportedClip& c : f.clips) {
      const ClipPaths p = paths_of(job.output, c.id);
      corpus::Caption cap;
      cap.text = c.caption;
      files::write_atomic(p.text, corpus::format_caption(cap) + "\n", job.sync);
      written.push_back(p.text);
      npy::encode({c.frames, kJoints, 3}, c.joints.data(), image);
      files::write_atomic(p.joints, image, job.sync);
      written.push_back(p.joints);
      npy::encode({c.frames - 1, feature_dim(kJoints)}, c.features.data(), image);
      files::write_atomic(p.features, image, job.sync);
      written.push_back(p.features);
    }
  } catch (...) {
    std::error_code ec;
    for (const std::string& w : written) fs::remove(w, ec);
    throw;
  }
}

void write_all_txt(const std::string& out, const std::vector<std::string>& ids,
                   batch::Progress& progress) {
  const std::string path = (fs::path(out) / "all.txt").string();
  std::vector<std::string> list;
  if (files::exists(path)) {
    try {
      list = corpus::read_id_list(path);
    } catch (const Error& e) {
      progress.message(std::string("warning: ") + e.what() + ": rewritten with this run's clips");
    }
  }
  std::set<std::string> have(list.begin(), list.end());
  for (const std::string& id : ids)
    if (have.insert(id).second) list.push_back(id);
  std::string text;
  for (const std::string& id : list) text += id + "\n";
  files::write_atomic(path, text);
}

}  // namespace

batch::Summary run_import(const ImportJob& job, const std::vector<std::string>& inputs) {
  const auto t0 = std::chrono::steady_clock::now();
  batch::Summary summary;
  summary.command = job.command_line.empty() ? "import" : job.command_line;
  summary.results.resize(inputs.size());
  for (std::size_t i = 0; i < inputs.size(); ++i) summary.results[i].input = inputs[i];
  const int threads = batch::thread_count(job.threads);
  batch::Progress progress(inputs.size(), "import", job.quiet);
  const std::atomic<bool>& stop = batch::interrupt_flag();
  std::vector<std::optional<ImportProbe>> probes(inputs.size());
  std::vector<std::vector<std::string>> ids(inputs.size());

  auto fail = [&](batch::Result& r, const std::string& why) {
    r.status = batch::Result::Status::kFailed;
    r.error = why;
    r.output.clear();
    if (!job.quiet) progress.message("failed: " + r.error);
    progress.tick(false, 0);
  };
  // Runs fn for input i, turning every exception into the input's failure.
  auto guarded = [&](std::size_t i, const std::function<void()>& fn) {
    batch::Result& r = summary.results[i];
    try {
      try {
        fn();
      } catch (const Error& e) {
        if (e.file().empty()) throw Error(r.input, e.what());
        throw;
      }
    } catch (const Error& e) {
      fail(r, e.what());
    } catch (const std::bad_alloc&) {
      fail(r, r.input + ": out of memory");
    } catch (const std::exception& e) {
      fail(r, r.input + ": internal error: " + e.what());
    }
  };

  // 1. What each input holds and the ids of its clips.
  batch::parallel_for(
      inputs.size(), threads,
      [&](std::size_t i, int) { guarded(i, [&] { probes[i] = probe_import(inputs[i]); }); }, &stop);

  // 2. Ids, in input order: an input whose ids collide with an earlier one's gets a suffixed stem.
  std::map<std::string, std::size_t> taken;
  std::vector<std::string> stems(inputs.size());
  for (std::size_t i = 0; i < inputs.size(); ++i) {
    if (!probes[i]) continue;
    const std::string base = import_stem(inputs[i]);
    std::string stem = base, clash;
    for (int k = 2;; ++k) {
      clash.clear();
      for (const std::string& s : probes[i]->suffixes)
        if (taken.count(stem + s)) {
          clash = stem + s;
          break;
        }
      if (clash.empty()) break;
      if (k == 2)
        summary.results[i].warnings.push_back("the id " + clash + " is also one of " +
                                              inputs[taken[clash]] + "'s");
      stem = base + "-" + std::to_string(k);
    }
    if (stem != base)
      summary.results[i].warnings.back() += ": this file's ids use the stem " + stem;
    stems[i] = stem;
    for (const std::string& s : probes[i]->suffixes) {
      ids[i].push_back(stem + s);
      taken[stem + s] = i;
    }
  }

  // 3. Import and write, every input on its own.
  std::vector<EncodeWorkspace> ws(static_cast<std::size_t>(threads));
  batch::parallel_for(
      inputs.size(), threads,
      [&](std::size_t i, int w) {
        if (!probes[i]) return;
        batch::Result& r = summary.results[i];
        if (job.skip_existing) {
          bool all = true;
          for (const std::string& id : ids[i]) {
            const ClipPaths p = paths_of(job.output, id);
            all = all && files::exists(p.text) && files::exists(p.joints) &&
                  files::exists(p.features);
          }
          if (all) {
            r.status = batch::Result::Status::kSkipped;
            r.output = job.output;
            progress.tick(true, 0);
            return;
          }
        }
        guarded(i, [&] {
          const ImportedFile f =
              import_file(inputs[i], stems[i], job.clip, ws[static_cast<std::size_t>(w)]);
          std::vector<std::string> got;
          for (const ImportedClip& c : f.clips) got.push_back(c.id);
          if (got != ids[i]) throw Error(inputs[i], "changed while being read");
          write_clips(f, job);
          r.status = batch::Result::Status::kOk;
          r.output = job.output;
          r.frames = 0;
          for (const ImportedClip& c : f.clips) r.frames += c.frames;
          r.warnings.insert(r.warnings.end(), f.warnings.begin(), f.warnings.end());
          for (const std::string& m : r.warnings)
            progress.message("warning: " + r.input + ": " + m);
          progress.tick(true, r.frames);
        });
      },
      &stop);

  // 4. all.txt: the ids it listed, then the clips of this run that are there.
  std::vector<std::string> listed;
  for (std::size_t i = 0; i < inputs.size(); ++i) {
    const auto st = summary.results[i].status;
    if (st == batch::Result::Status::kOk || st == batch::Result::Status::kSkipped)
      listed.insert(listed.end(), ids[i].begin(), ids[i].end());
  }
  if (!listed.empty()) {
    try {
      write_all_txt(job.output, listed, progress);
    } catch (const Error& e) {
      progress.message(std::string("error: ") + e.what());
      for (auto& r : summary.results)
        if (r.status == batch::Result::Status::kOk) {
          r.status = batch::Result::Status::kFailed;
          r.error = std::string("all.txt not written: ") + e.what();
        }
    }
  }
  progress.finish();
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!job.summary_path.empty()) {
    nlohmann::ordered_json j = nlohmann::ordered_json::parse(summary.to_json());
    auto& arr = j["results"];
    for (std::size_t i = 0; i < inputs.size() && i < arr.size(); ++i) {
      const auto st = summary.results[i].status;
      arr[i]["clips"] = (st == batch::Result::Status::kOk || st == batch::Result::Status::kSkipped)
                            ? ids[i]
                            : std::vector<std::string>{};
    }
    files::write_atomic(job.summary_path,
                        j.dump(1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
  }
  return summary;
}

}  // namespace h3d::converters
