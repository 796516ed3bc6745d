#include "mapper/dataset.hpp"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <mutex>

#include <nlohmann/json.hpp>

#include "converters/convert_job.hpp"
#include "converters/features.hpp"
#include "converters/motion_ops.hpp"
#include "converters/synth.hpp"
#include "formats/batch.hpp"
#include "formats/corpus.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npz.hpp"

namespace fs = std::filesystem;

namespace h3d::mapper {

bool DatasetOptions::IsValid(std::string* why) const {
  auto no = [why](const char* w) {
    if (why) *why = w;
    return false;
  };
  if (!(validation >= 0 && validation < 1)) return no("validation must be in [0, 1)");
  return spec.IsValid(why);
}

bool is_mirror_id(const std::string& id) {
  return id.size() > 1 && id[0] == 'M';
}

std::vector<std::size_t> LimbDataset::split(bool validation_side) const {
  std::vector<std::size_t> out;
  for (std::size_t i = 0; i < clip.size(); ++i)
    if ((validation[static_cast<std::size_t>(clip[i])] != 0) == validation_side) out.push_back(i);
  return out;
}

void LimbDataset::save(const std::string& path) const {
  npz::Writer w;
  w.add("spec", {frames(), 28}, spec.data());
  w.add("clip", {frames()}, clip.data());
  w.add("validation", {validation.size()}, validation.data());
  nlohmann::ordered_json meta;
  meta["format"] = "h3dkit limb dataset 1";
  meta["spec_mode"] = spec_mode;
  meta["clips"] = clip_names;
  const std::string text = meta.dump();
  const std::vector<std::uint8_t> bytes(text.begin(), text.end());
  w.add("h3d_metadata", {bytes.size()}, bytes.data());
  w.save(path);
}

LimbDataset LimbDataset::load(const std::string& path) {
  const npz::Archive a = npz::Archive::load(path);
  for (const char* k : {"spec", "clip", "validation", "h3d_metadata"})
    if (!a.contains(k))
      throw Error(path, std::string("has no '") + k + "' entry: not an h3d dataset");
  LimbDataset d;
  const auto spec = a.get<float>("spec");
  const auto clip = a.get<std::int32_t>("clip");
  const auto val = a.get<std::uint8_t>("validation");
  if (spec.rank() != 2 || spec.dim(1) != 28)
    throw Error(path, "spec must be (N, 28), is " + npy::shape_str(spec.shape));
  if (clip.rank() != 1 || clip.dim(0) != spec.dim(0))
    throw Error(path, "clip must be (N,) like spec");
  const auto meta_bytes = a.get<std::uint8_t>("h3d_metadata");
  try {
    const auto j =
        nlohmann::json::parse(std::string(meta_bytes.data.begin(), meta_bytes.data.end()));
    d.spec_mode = j.value("spec_mode", "paper");
    d.clip_names = j.at("clips").get<std::vector<std::string>>();
  } catch (const nlohmann::json::exception& e) {
    throw Error(path, std::string("bad metadata: ") + e.what());
  }
  if (d.clip_names.size() != val.size())
    throw Error(path, "clip names and validation flags differ in number");
  for (std::int32_t c : clip.data)
    if (c < 0 || static_cast<std::size_t>(c) >= d.clip_names.size())
      throw Error(path, "clip index out of range");
  d.spec = spec.data;
  d.clip = clip.data;
  d.validation = val.data;
  return d;
}

namespace {

// The validation side of a clip: a stable hash of its id without the mirror's "M", so that a clip
// and its mirror are on the same side.
bool held_out(const std::string& id, double fraction, std::uint64_t seed) {
  const std::string base = is_mirror_id(id) ? id.substr(1) : id;
  const std::uint64_t h = batch::stable_hash(base + "#" + std::to_string(seed));
  return static_cast<double>(h % 1000003) / 1000003.0 < fraction;
}

struct ClipSpecs {
  std::string id;
  std::vector<double> spec;  // (T, 28)
  std::string error;
};

}  // namespace

LimbDataset build_dataset(const std::vector<std::string>& inputs, const DatasetOptions& opt) {
  std::string why;
  if (!opt.IsValid(&why)) throw Error("invalid dataset options: " + why);
  LimbDataset d;
  d.spec_mode = spec_mode_name(opt.spec.mode);
  // A HumanML3D root gives its joints (new_joints/), or its features when it has no joints.
  std::vector<batch::Job> jobs;
  for (const std::string& in : inputs) {
    const bool joints = files::is_directory((fs::path(in) / corpus::kJointDir).string());
    const char* sub = joints ? corpus::kJointDir : corpus::kFeatureDir;
    for (batch::Job& j : batch::plan({in}, {sub, sub}, "")) jobs.push_back(std::move(j));
  }
  if (jobs.empty() && opt.random_poses == 0) throw Error("no .npy clips found in the inputs");
  const converters::Skeleton& skel = converters::Skeleton::humanml3d();
  // Ids present, to know whether a clip's mirror is already in the corpus.
  std::vector<std::string> ids;
  for (const auto& j : jobs) ids.push_back(files::stem(j.input));
  std::vector<std::string> sorted_ids = ids;
  std::sort(sorted_ids.begin(), sorted_ids.end());
  auto have = [&](const std::string& id) {
    return std::binary_search(sorted_ids.begin(), sorted_ids.end(), id);
  };

  std::vector<ClipSpecs> results(jobs.size() * (opt.mirror ? 2 : 1));
  const int threads = batch::thread_count(opt.threads);
  std::vector<converters::ClipWorkspace> ws(static_cast<std::size_t>(threads));
  batch::Progress progress(jobs.size(), "dataset", opt.quiet);
  batch::parallel_for(jobs.size(), threads, [&](std::size_t i, int w) {
    converters::ClipWorkspace& cw = ws[static_cast<std::size_t>(w)];
    ClipSpecs& r = results[i * (opt.mirror ? 2 : 1)];
    r.id = ids[i];
    try {
      npy::load(jobs[i].input, cw.input, cw.file);
      const auto& s = cw.input.shape;
      std::size_t T = 0;
      std::vector<double> joints;
      if (s.size() == 3 && s[1] == 4 && s[2] == 7) {  // already a spec
        r.spec = cw.input.data;
        progress.tick(true, s[0]);
        return;
      }
      const converters::ClipShape cs = converters::classify(s);
      T = cs.frames;
      if (T == 0) throw Error("empty clip (0 frames)");
      if (cs.joints != 22) throw Error("expected 22 joints, got " + std::to_string(cs.joints));
      if (cs.features) {
        joints.resize(T * 66);
        converters::decode(cw.input.data.data(), T, 22, joints.data());
      } else {
        joints = cw.input.data;
      }
      r.spec.resize(T * 28);
      limb_spec(joints.data(), T, opt.spec, r.spec.data());
      if (opt.mirror && !is_mirror_id(r.id) && !have("M" + r.id)) {
        ClipSpecs& m = results[i * 2 + 1];
        m.id = "M" + r.id;
        converters::mirror_joints(joints.data(), T, skel);
        m.spec.resize(T * 28);
        limb_spec(joints.data(), T, opt.spec, m.spec.data());
      }
      progress.tick(true, T);
    } catch (const Error& e) {
      r.error = e.file().empty() ? jobs[i].input + ": " + e.what() : e.what();
      r.spec.clear();
      if (!opt.quiet) progress.message("failed: " + r.error);
      progress.tick(false, 0);
    }
  });
  progress.finish();
  auto add_clip = [&](const std::string& id, const double* spec, std::size_t T) {
    const auto c = static_cast<std::int32_t>(d.clip_names.size());
    d.clip_names.push_back(id);
    d.validation.push_back(held_out(id, opt.validation, opt.seed) ? 1 : 0);
    for (std::size_t k = 0; k < T * 28; ++k) d.spec.push_back(static_cast<float>(spec[k]));
    d.clip.insert(d.clip.end(), T, c);
  };
  for (const ClipSpecs& r : results) {
    if (!r.error.empty()) d.failures.push_back(r.error);
    if (r.id.empty() || r.spec.empty()) continue;
    add_clip(r.id, r.spec.data(), r.spec.size() / 28);
  }
  if (opt.random_poses > 0) {
    const std::vector<double> poses = converters::random_poses(opt.random_poses, opt.seed);
    std::vector<double> spec(28);
    SpecOptions so = opt.spec;
    for (std::size_t i = 0; i < opt.random_poses; ++i) {
      limb_spec(poses.data() + i * 66, 1, so, spec.data());
      add_clip("random_pose_" + std::to_string(i), spec.data(), 1);
    }
  }
  if (d.frames() == 0)
    throw Error("no usable clip in the inputs (" + std::to_string(d.failures.size()) + " failed)");
  return d;
}

}  // namespace h3d::mapper
