// h3d bvh import / export as batch jobs.

#include "converters/mocap_job.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>

#include "formats/corpus.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"

namespace fs = std::filesystem;

namespace h3d::converters {

namespace {

batch::RunOptions run_options(const MocapRun& r, const std::string& command,
                              const std::string& label) {
  batch::RunOptions ro;
  ro.output = r.output;
  ro.threads = r.threads;
  ro.quiet = r.quiet;
  ro.skip_existing = r.skip_existing;
  ro.sync = r.sync;
  ro.shard = r.shard;
  ro.summary_path = r.summary_path;
  ro.command = r.command_line.empty() ? command : r.command_line;
  ro.label = label;
  return ro;
}

void to_float(const std::vector<double>& v, std::vector<float>& out) {
  out.resize(v.size());
  for (std::size_t k = 0; k < v.size(); ++k) out[k] = static_cast<float>(v[k]);
}

}  // namespace

const std::vector<std::string>& mocap_suffixes() {
  static const std::vector<std::string> s = {".bvh", ".fbx", ".dae", ".gltf", ".glb"};
  return s;
}

std::vector<batch::Job> plan_mocap_import(const MocapImportJob& job) {
  std::vector<batch::Job> jobs =
      batch::plan(job.run.inputs, batch::CorpusMapping{}, "", nullptr, mocap_suffixes(), ".npy");
  if (!job.flat) {
    const char* dir = job.to == Target::kJoints ? corpus::kJointDir : corpus::kFeatureDir;
    for (batch::Job& j : jobs) j.output_rel = (fs::path(dir) / j.output_rel).string();
  }
  return jobs;
}

batch::Summary run_mocap_import(const MocapImportJob& job, std::vector<batch::Job> jobs) {
  const Skeleton& sk = Skeleton::humanml3d();
  const bool features = job.to == Target::kFeatures;
  const batch::RunOptions ro = run_options(
      job.run, std::string("bvh import --to ") + (features ? "features" : "joints"), "bvh import");
  std::vector<EncodeWorkspace> ws(static_cast<std::size_t>(batch::thread_count(job.run.threads)));
  return batch::run(ro, std::move(jobs), [&](const batch::Job& j, int w, batch::Output& out) {
    const ImportedMotion m = import_motion(j.input, job.import);
    for (const std::string& n : m.report.notes) out.warnings.push_back("note: " + n);
    for (const std::string& x : m.report.warnings) out.warnings.push_back(x);
    const std::size_t T = m.frames;
    if (!features) {
      out.shape = {T, sk.joints(), 3};
      to_float(m.joints, out.data);
      return;
    }
    if (T < 2) {
      char fps[32];
      std::snprintf(fps, sizeof fps, "%g", job.import.fps);
      throw Error(std::string("encoding needs at least 2 frames at ") + fps +
                  " fps, the clip has " + std::to_string(T));
    }
    const std::size_t D = feature_dim(sk.joints());
    std::vector<double> f((T - 1) * D);
    encode(m.joints.data(), T, sk, job.encode, ws[static_cast<std::size_t>(w)], f.data());
    out.shape = {T - 1, D};
    to_float(f, out.data);
    if (job.flat) return;
    // The corpus pairs each feature file with its decoding (what `h3d convert --to joints` makes
    // of the float32 features): written first, so the features' presence means both are there.
    for (std::size_t k = 0; k < f.size(); ++k) f[k] = out.data[k];
    std::vector<double> joints((T - 1) * sk.joints() * 3);
    decode(f.data(), T - 1, sk.joints(), joints.data());
    std::vector<float> jf;
    to_float(joints, jf);
    std::string image;
    npy::encode({T - 1, sk.joints(), 3}, jf.data(), image);
    const fs::path rel = fs::path(j.output_rel).lexically_relative(corpus::kFeatureDir);
    files::write_atomic((fs::path(job.run.output) / corpus::kJointDir / rel).string(), image,
                        job.run.sync);
  });
}

std::vector<batch::Job> plan_bvh_export(const BvhExportJob& job) {
  return batch::plan(job.run.inputs, batch::CorpusMapping{corpus::kJointDir, ""}, "", nullptr,
                     {".npy"}, ".bvh");
}

batch::Summary run_bvh_export(const BvhExportJob& job, std::vector<batch::Job> jobs) {
  const Skeleton& sk = Skeleton::humanml3d();
  const batch::RunOptions ro = run_options(job.run, "bvh export", "bvh export");
  const std::size_t nt = static_cast<std::size_t>(batch::thread_count(job.run.threads));
  std::vector<npy::Array<double>> arrays(nt);
  std::vector<std::vector<char>> scratch(nt);
  return batch::run(ro, std::move(jobs), [&](const batch::Job& j, int w, batch::Output& out) {
    npy::Array<double>& a = arrays[static_cast<std::size_t>(w)];
    npy::load(j.input, a, scratch[static_cast<std::size_t>(w)]);
    const ClipShape cs = classify(a.shape);
    if (cs.frames == 0) throw Error("empty clip (0 frames)");
    if (cs.joints != sk.joints())
      throw Error("expected the 22 joints of the HumanML3D skeleton, got " +
                  std::to_string(cs.joints));
    for (std::size_t k = 0; k < a.size(); ++k)
      if (!std::isfinite(a.data[k]))
        throw Error(std::string(std::isnan(a.data[k]) ? "contains NaN" : "contains infinity") +
                    " (first at frame " + std::to_string(k / (a.size() / cs.frames)) + ")");
    std::vector<double> joints;
    const double* p = a.data.data();
    if (cs.features) {
      joints.resize(cs.frames * sk.joints() * 3);
      decode(a.data.data(), cs.frames, sk.joints(), joints.data());
      p = joints.data();
    }
    BvhExportReport rep;
    out.bytes = export_bvh(p, cs.frames, job.bvh, &rep);
    out.shape = {cs.frames};
    out.warnings = rep.warnings;
  });
}

}  // namespace h3d::converters
