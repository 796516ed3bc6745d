#include "diffusion/dataset.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>

#include "converters/features.hpp"
#include "converters/motion_ops.hpp"
#include "converters/skeleton.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"

namespace h3d::diffusion {
namespace fs = std::filesystem;

std::size_t MotionSet::train_clips() const {
  return static_cast<std::size_t>(
      std::count_if(clips.begin(), clips.end(), [](const MotionClip& c) { return !c.validation; }));
}
std::size_t MotionSet::validation_clips() const { return clips.size() - train_clips(); }

namespace {

// FNV-1a: a split by id that does not depend on the platform or the order of the files.
std::uint64_t fnv1a(const std::string& s) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

// The motion played `speed` times as fast: frame k at the original time k * speed, linearly
// interpolated.
std::vector<double> resample_joints(const std::vector<double>& j, double speed) {
  const std::size_t n = j.size() / 66;
  if (speed == 1.0 || n < 2) return j;
  const std::size_t m = static_cast<std::size_t>(std::floor(static_cast<double>(n - 1) / speed)) + 1;
  std::vector<double> out(m * 66);
  for (std::size_t k = 0; k < m; ++k) {
    const double t = std::min(static_cast<double>(n - 1), static_cast<double>(k) * speed);
    const std::size_t a = std::min(n - 2, static_cast<std::size_t>(t));
    const double w = t - static_cast<double>(a);
    for (std::size_t c = 0; c < 66; ++c)
      out[k * 66 + c] = (1 - w) * j[a * 66 + c] + w * j[(a + 1) * 66 + c];
  }
  return out;
}

std::string swap_side(const std::string& w) {
  std::string l = w;
  for (char& c : l) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  std::string r;
  if (l == "left") r = "right";
  else if (l == "right") r = "left";
  else if (l == "clockwise") r = "counterclockwise";
  else if (l == "counterclockwise" || l == "anticlockwise") r = "clockwise";
  else if (l == "counter-clockwise" || l == "anti-clockwise") r = "clockwise";
  else return w;
  if (!w.empty() && std::isupper(static_cast<unsigned char>(w[0])))
    r[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(r[0])));
  return r;
}

// External sentence embeddings of a clip's captions: (K, E), one row per caption line.
std::vector<std::vector<float>> read_embeddings(const std::string& path, std::size_t captions) {
  const npy::Array<float> a = npy::load<float>(path);
  if (a.rank() == 1 && captions == 1) return {a.data};
  if (a.rank() != 2 || a.dim(0) != captions || a.dim(1) == 0)
    throw Error(path, "shape " + npy::shape_str(a.shape) + ": expected (" +
                          std::to_string(captions) + ", E), one embedding per caption line");
  for (float v : a.data)
    if (!std::isfinite(v)) throw Error(path, "non-finite values");
  std::vector<std::vector<float>> out(captions);
  for (std::size_t k = 0; k < captions; ++k)
    out[k].assign(a.data.begin() + static_cast<std::ptrdiff_t>(k * a.dim(1)),
                  a.data.begin() + static_cast<std::ptrdiff_t>((k + 1) * a.dim(1)));
  return out;
}

// Ids of a root: all.txt where present, else the clip files' stems.
std::vector<std::string> root_ids(const std::string& root) {
  const std::string all = root + "/all.txt";
  if (files::exists(all)) return corpus::read_id_list(all);
  std::vector<std::string> ids;
  for (const char* dir : {corpus::kFeatureDir, corpus::kJointDir}) {
    const std::string d = root + "/" + dir;
    if (!files::is_directory(d)) continue;
    for (const auto& e : fs::directory_iterator(d)) {
      if (e.path().extension() == ".npy") ids.push_back(e.path().stem().string());
    }
    if (!ids.empty()) break;
  }
  std::sort(ids.begin(), ids.end());
  return ids;
}

}  // namespace

corpus::Caption mirror_caption(const corpus::Caption& c) {
  corpus::Caption m = c;
  // The text word by word, keeping everything between words.
  std::string out, w;
  auto flush = [&] {
    out += swap_side(w);
    w.clear();
  };
  for (char ch : c.text) {
    if (std::isalpha(static_cast<unsigned char>(ch)) || ch == '-') {
      w.push_back(ch);
    } else {
      flush();
      out.push_back(ch);
    }
  }
  flush();
  m.text = out;
  for (corpus::Token& t : m.tokens) t.word = swap_side(t.word);
  return m;
}

MotionSet load_motion_set(const std::vector<std::string>& roots, const MotionSetOptions& opt) {
  MotionSet set;
  for (double v : opt.speeds)
    if (!(v >= 0.25 && v <= 4)) throw Error("speeds must be in [0.25, 4]");
  const converters::Skeleton& skel = converters::Skeleton::humanml3d();
  converters::EncodeWorkspace ws;
  for (const std::string& root : roots) {
    if (!corpus::is_root(root)) {
      set.skipped.push_back(root + ": not a HumanML3D root (no new_joint_vecs/ or new_joints/)");
      continue;
    }
    const std::string rname = fs::path(root).lexically_normal().filename().string();
    std::vector<std::string> ids;
    try {
      ids = root_ids(root);
    } catch (const Error& e) {
      set.skipped.push_back(e.what());
      continue;
    }
    for (const std::string& id : ids) {
      const std::string fpath = root + "/" + corpus::kFeatureDir + "/" + id + ".npy";
      const std::string jpath = root + "/" + corpus::kJointDir + "/" + id + ".npy";
      const std::string tpath = root + "/" + corpus::kTextDir + "/" + id + ".txt";
      MotionClip clip;
      std::vector<double> joints;
      std::string where;
      try {
        std::vector<double> feats;
        std::size_t frames = 0;
        if (files::exists(fpath)) {
          where = fpath;
          const npy::Array<double> a = npy::load<double>(fpath);
          if (a.rank() != 2 || a.dim(1) != kFeatureDim)
            throw Error(fpath, "shape " + npy::shape_str(a.shape) + " is not (T, 263)");
          feats = a.data;
          frames = a.dim(0);
        } else {
          where = jpath;
          const npy::Array<double> a = npy::load<double>(jpath);
          if (a.rank() != 3 || a.dim(1) != 22 || a.dim(2) != 3)
            throw Error(jpath, "shape " + npy::shape_str(a.shape) + " is not (T, 22, 3)");
          if (a.dim(0) < 2) throw Error(jpath, "fewer than 2 frames");
          joints = a.data;
          feats.resize((a.dim(0) - 1) * kFeatureDim);
          converters::encode(joints.data(), a.dim(0), skel, {}, ws, feats.data());
          frames = a.dim(0) - 1;
        }
        for (double v : feats)
          if (!std::isfinite(v)) throw Error(where, "non-finite feature values");
        if (frames < opt.min_frames)
          throw Error(where, std::to_string(frames) + " frames, fewer than the " +
                                 std::to_string(opt.min_frames) + " a training clip needs");
        where = tpath;
        clip.captions = corpus::read_captions(tpath);
        if (clip.captions.empty()) throw Error(tpath, "no caption");
        std::vector<std::vector<float>> mirror_emb;
        if (!opt.text_embeddings.empty()) {
          const std::string dir = root + "/" + opt.text_embeddings + "/";
          clip.embeddings = read_embeddings(dir + id + ".npy", clip.captions.size());
          if (files::exists(dir + "M" + id + ".npy"))
            mirror_emb = read_embeddings(dir + "M" + id + ".npy", clip.captions.size());
        }
        clip.id = rname + "/" + id;
        clip.frames = frames;
        clip.features.assign(feats.begin(), feats.end());
        clip.validation = opt.validation > 0 &&
                          static_cast<double>(fnv1a(id) % 10000) < opt.validation * 10000;
        // Variants from the joints (decoded where the clip came as features): the mirror, and
        // every clip played at the other speeds.
        const bool other_speeds =
            std::any_of(opt.speeds.begin(), opt.speeds.end(), [](double v) { return v != 1.0; });
        if ((opt.mirror || other_speeds) && joints.empty()) {
          joints.resize(frames * 22 * 3);
          converters::decode(feats.data(), frames, 22, joints.data());
        }
        struct Source {
          std::string prefix;
          std::vector<double> joints;
          std::vector<corpus::Caption> captions;
          std::vector<std::vector<float>> embeddings;
        };
        std::vector<Source> sources;
        if (opt.mirror || other_speeds) sources.push_back({"", joints, clip.captions, clip.embeddings});
        if (opt.mirror && (opt.text_embeddings.empty() || !mirror_emb.empty())) {
          Source m{"M", joints, {}, mirror_emb};
          converters::mirror_joints(m.joints.data(), m.joints.size() / 66, skel);
          for (const corpus::Caption& c : clip.captions) m.captions.push_back(mirror_caption(c));
          sources.push_back(std::move(m));
        }
        for (std::size_t k = 0; k < sources.size(); ++k)
          for (double speed : opt.speeds) {
            if (k == 0 && speed == 1.0) continue;  // the clip as read
            const std::vector<double> j = resample_joints(sources[k].joints, speed);
            const std::size_t jf = j.size() / 66;
            if (jf < 2 || jf - 1 < opt.min_frames) continue;
            std::vector<double> f((jf - 1) * kFeatureDim);
            converters::encode(j.data(), jf, skel, {}, ws, f.data());
            MotionClip v;
            v.id = rname + "/" + sources[k].prefix + id;
            if (speed != 1.0) {
              char buf[32];
              std::snprintf(buf, sizeof buf, "@%gx", speed);
              v.id += buf;
            }
            v.frames = jf - 1;
            v.features.assign(f.begin(), f.end());
            v.captions = sources[k].captions;
            v.embeddings = sources[k].embeddings;
            v.validation = clip.validation;
            set.clips.push_back(std::move(v));
          }
        if (std::find(opt.speeds.begin(), opt.speeds.end(), 1.0) != opt.speeds.end())
        set.clips.push_back(std::move(clip));
      } catch (const Error& e) {
        set.skipped.push_back(e.what());
      }
    }
  }
  // Long clips cut into pieces of at most max_frames (each keeps the captions).
  std::vector<MotionClip> cut;
  for (MotionClip& c : set.clips) {
    if (c.frames <= opt.max_frames) {
      cut.push_back(std::move(c));
      continue;
    }
    for (std::size_t s = 0, k = 0; s + opt.min_frames <= c.frames; s += opt.max_frames, ++k) {
      MotionClip p;
      p.id = c.id + "#" + std::to_string(k);
      p.frames = std::min(opt.max_frames, c.frames - s);
      p.features.assign(c.features.begin() + static_cast<std::ptrdiff_t>(s * kFeatureDim),
                        c.features.begin() + static_cast<std::ptrdiff_t>((s + p.frames) * kFeatureDim));
      p.captions = c.captions;
      p.embeddings = c.embeddings;
      p.validation = c.validation;
      cut.push_back(std::move(p));
    }
  }
  set.clips = std::move(cut);
  if (!opt.text_embeddings.empty() && !set.clips.empty()) {
    const std::size_t E = set.clips.front().embeddings.front().size();
    for (const MotionClip& c : set.clips)
      for (const auto& e : c.embeddings)
        if (e.size() != E)
          throw Error("the text embeddings have different sizes (" + std::to_string(E) + " and " +
                      std::to_string(e.size()) + ", clip " + c.id + ")");
  }
  if (set.clips.empty()) {
    std::string why = "no training clip could be read";
    if (!set.skipped.empty()) why += " (first problem: " + set.skipped.front() + ")";
    throw Error(why);
  }
  return set;
}

void feature_statistics(const MotionSet& set, std::vector<double>& mean, std::vector<double>& std,
                        double min_std) {
  mean.assign(kFeatureDim, 0.0);
  std.assign(kFeatureDim, 0.0);
  std::vector<double> sq(kFeatureDim, 0.0);
  double n = 0;
  for (const MotionClip& c : set.clips) {
    if (c.validation) continue;
    for (std::size_t t = 0; t < c.frames; ++t)
      for (std::size_t d = 0; d < kFeatureDim; ++d) mean[d] += c.features[t * kFeatureDim + d];
    n += static_cast<double>(c.frames);
  }
  if (n == 0) throw Error("no training frames to compute the feature statistics from");
  for (double& m : mean) m /= n;
  for (const MotionClip& c : set.clips) {
    if (c.validation) continue;
    for (std::size_t t = 0; t < c.frames; ++t)
      for (std::size_t d = 0; d < kFeatureDim; ++d) {
        const double e = c.features[t * kFeatureDim + d] - mean[d];
        sq[d] += e * e;
      }
  }
  for (std::size_t d = 0; d < kFeatureDim; ++d) std[d] = std::max(min_std, std::sqrt(sq[d] / n));
}

}  // namespace h3d::diffusion
