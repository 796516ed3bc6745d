#include "converters/convert_job.hpp"

#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>

#include "converters/motion_ops.hpp"
#include "converters/plausibility.hpp"
#include "converters/src/finite.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"

namespace fs = std::filesystem;

namespace h3d::converters {

ClipShape classify(const std::vector<std::size_t>& shape_in) {
  // Leading dimensions of size 1 (a batch of one) are dropped only while the shape is not a clip
  // yet, so that a one-frame clip (1, 22, 3) stays a clip.
  std::vector<std::size_t> s = shape_in;
  for (;;) {
    ClipShape c;
    if (s.size() == 2 && joints_for_dim(s[1]) != 0) {
      c.features = true;
      c.frames = s[0];
      c.joints = joints_for_dim(s[1]);
      return c;
    }
    if (s.size() == 3 && s[2] == 3 && s[1] >= 2) {
      c.frames = s[0];
      c.joints = s[1];
      return c;
    }
    if (s.size() == 2 && s[1] == 66) {
      c.frames = s[0];
      c.joints = 22;
      return c;
    }
    if (s.size() > 2 && s.front() == 1) {
      s.erase(s.begin());
      continue;
    }
    throw Error("expected (T, 263) features or (T, 22, 3) joints, got shape " +
                npy::shape_str(shape_in));
  }
}

namespace {

// The error on the first value that is not finite, in[k].
template <class V>
[[noreturn]] void not_finite(const V* in, std::size_t k, std::size_t row) {
  throw Error(std::string(std::isnan(in[k]) ? "contains NaN" : "contains infinity") +
              " (first at frame " + std::to_string(k / row) + ")");
}

template <class V>
void check_finite_impl(const V* in, std::size_t begin, std::size_t end, std::size_t row) {
  if (detail::all_finite(in + begin, end - begin)) return;
  std::size_t k = begin;
  while (std::isfinite(in[k])) ++k;
  not_finite(in, k, row);
}

// The checks every clip of shape `shape` (classified as cs) passes: frames, finite values (unless
// `values` is false: the caller checks them). Its shape, frames kept and row length.
struct CheckedClip {
  ClipShape cs;
  std::size_t T = 0, row = 0, size = 0;
};

template <class V>
CheckedClip check_clip(const ClipOptions& opt, const ClipShape& cs,
                       const std::vector<std::size_t>& shape, const V* in, bool values) {
  CheckedClip c;
  c.cs = cs;
  c.size = 1;
  for (std::size_t d : shape) c.size *= d;
  if (c.cs.frames == 0) throw Error("empty clip (0 frames)");
  c.row = c.size / c.cs.frames;
  if (values) check_finite_impl(in, 0, c.size, c.row);
  c.T = c.cs.frames;
  if (opt.length > 0 && opt.length < c.T) c.T = opt.length;
  return c;
}

// A plain decode of a clip into float32 joints `dst` (T x J x 3); its warnings. Its values are
// checked on the way, or, with denorm, before (by check_clip(): `values` = opt.denorm).
template <class V>
std::vector<std::string> decode_checked(const ClipOptions& opt, const CheckedClip& c, const V* in,
                                        ClipWorkspace& ws, float* dst) {
  const std::size_t J = c.cs.joints;
  if (opt.denorm) {
    ws.features.assign(in, in + c.T * c.row);
    denormalize(ws.features.data(), c.T, c.row, *opt.denorm);
    decode(ws.features.data(), c.T, J, dst);
  } else {
    const std::size_t bad = decode_finite(in, c.T, J, dst);
    if (bad != kAllFinite) not_finite(in, bad, c.row);
    check_finite_impl(in, c.T * c.row, c.size, c.row);  // frames past opt.length are checked too
  }
  const Skeleton& skel = Skeleton::humanml3d();
  if (opt.check_plausibility && J == skel.joints()) return plausibility_warnings(dst, c.T, skel);
  return {};
}

template <class V>
std::vector<std::string> decode_clip_impl(const ClipOptions& opt,
                                          const std::vector<std::size_t>& shape, const V* in,
                                          ClipWorkspace& ws, float* out) {
  const ClipShape cs = classify(shape);
  if (!is_plain_decode(opt, cs))
    throw Error("decode_clip: not a plain decode (features to joints, no mirror or smoothing)");
  return decode_checked(opt, check_clip(opt, cs, shape, in, opt.denorm.has_value()), in, ws, out);
}

// convert_clip() of float or double input: float values are converted to double where they are
// read (exactly), so that both give the same results.
template <class V>
void convert_clip_impl(const ClipOptions& opt, const std::vector<std::size_t>& shape, const V* in,
                       ClipWorkspace& ws, ClipOutput& out) {
  const Skeleton& skel = Skeleton::humanml3d();
  out.warnings.clear();
  const ClipShape cs = classify(shape);
  if (!opt.keep_joints && is_plain_decode(opt, cs)) {
    const CheckedClip c = check_clip(opt, cs, shape, in, opt.denorm.has_value());
    out.shape = {c.T, cs.joints, 3};
    out.data.resize(c.T * cs.joints * 3);
    out.warnings = decode_checked(opt, c, in, ws, out.data.data());
    return;
  }
  const CheckedClip checked = check_clip(opt, cs, shape, in, true);
  const std::size_t J = cs.joints, T = checked.T, row = checked.row;

  if (cs.features) {
    if (J != skel.joints() && (opt.to == Target::kFeatures || opt.mirror))
      throw Error("features of " + std::to_string(J) +
                  " joints can be decoded but not mirrored or "
                  "re-encoded (only the 22-joint HumanML3D skeleton is known)");
    ws.joints.resize(T * J * 3);
    if (opt.denorm) {
      ws.features.assign(in, in + T * row);
      denormalize(ws.features.data(), T, row, *opt.denorm);
      decode(ws.features.data(), T, J, ws.joints.data());
    } else {
      decode(in, T, J, ws.joints.data());
    }
    if (opt.check_plausibility && J == skel.joints())
      out.warnings = plausibility_warnings(ws.joints.data(), T, skel);
  } else {
    if (opt.denorm) throw Error("--denorm applies to features, but this file holds joints");
    if (J != skel.joints())
      throw Error("expected 22 joints (HumanML3D skeleton), got " + std::to_string(J));
    ws.joints.assign(in, in + T * J * 3);
  }
  if (opt.mirror) mirror_joints(ws.joints.data(), T, skel);
  if (opt.smooth_sigma > 0)
    gaussian_filter_time(ws.joints.data(), T, J * 3, opt.smooth_sigma, ws.scratch);

  if (opt.to == Target::kJoints) {
    out.shape = {T, J, 3};
    out.data.resize(T * J * 3);
    const double* src = ws.joints.data();
    float* dst = out.data.data();
    for (std::size_t k = 0; k < T * J * 3; ++k) dst[k] = static_cast<float>(src[k]);
    return;
  }
  const std::size_t D = feature_dim(J);
  if (T < 2) throw Error("encoding needs at least 2 frames, the clip has " + std::to_string(T));
  ws.features.resize((T - 1) * D);
  encode(ws.joints.data(), T, skel, opt.encode, ws.enc, ws.features.data());
  out.shape = {T - 1, D};
  out.data.resize((T - 1) * D);
  for (std::size_t k = 0; k < out.data.size(); ++k)
    out.data[k] = static_cast<float>(ws.features[k]);
}

}  // namespace

void convert_clip(const ClipOptions& opt, const std::vector<std::size_t>& shape, const double* in,
                  ClipWorkspace& ws, ClipOutput& out) {
  convert_clip_impl(opt, shape, in, ws, out);
}

void convert_clip(const ClipOptions& opt, const std::vector<std::size_t>& shape, const float* in,
                  ClipWorkspace& ws, ClipOutput& out) {
  convert_clip_impl(opt, shape, in, ws, out);
}

void check_finite(const double* values, std::size_t begin, std::size_t end, std::size_t row) {
  check_finite_impl(values, begin, end, row);
}

void check_finite(const float* values, std::size_t begin, std::size_t end, std::size_t row) {
  check_finite_impl(values, begin, end, row);
}

bool is_plain_decode(const ClipOptions& opt, const ClipShape& cs) {
  return cs.features && opt.to == Target::kJoints && !opt.mirror && !(opt.smooth_sigma > 0);
}

std::vector<std::string> decode_clip(const ClipOptions& opt, const std::vector<std::size_t>& shape,
                                     const double* in, ClipWorkspace& ws, float* out) {
  return decode_clip_impl(opt, shape, in, ws, out);
}

std::vector<std::string> decode_clip(const ClipOptions& opt, const std::vector<std::size_t>& shape,
                                     const float* in, ClipWorkspace& ws, float* out) {
  return decode_clip_impl(opt, shape, in, ws, out);
}

void convert_clip(const ClipOptions& opt, ClipWorkspace& ws, ClipOutput& out) {
  convert_clip(opt, ws.input.shape, ws.input.data.data(), ws, out);
}

void convert_file(const ClipOptions& opt, const std::string& path, ClipWorkspace& ws,
                  ClipOutput& out) {
  ws.held.open(path);
  const bool whole = ws.held.guarded([&] {
    const npy::Header h = npy::parse_header(ws.held.data(), ws.held.size(), path);
    const npy::DType f32{npy::Kind::kFloat, 4, false};
    if (h.dtype == f32 && !h.fortran_order && h.data_offset % alignof(float) == 0) {
      // parse_header() checked the file's size against the shape.
      convert_clip(opt, h.shape, reinterpret_cast<const float*>(ws.held.data() + h.data_offset),
                   ws, out);
    } else {
      npy::decode(ws.held.data(), ws.held.size(), path, ws.input);
      convert_clip(opt, ws, out);
    }
  });
  ws.held.close();
  if (!whole) throw Error(path, "changed while it was read (it shrank): not converted");
}

std::size_t convert_human_clip(const ClipOptions& opt, ClipWorkspace& ws, ClipOutput& out,
                               const std::string& expected) {
  auto& shp = ws.input.shape;
  while (shp.size() > 3 && shp.front() == 1) shp.erase(shp.begin());
  if (shp == std::vector<std::size_t>{1, 22, 3}) shp = {1, 66};
  ClipShape cs;
  try {
    cs = classify(shp);
  } catch (const Error&) {
    throw Error("expected " + expected + ", got shape " + npy::shape_str(shp));
  }
  if (cs.joints != 22)
    throw Error("expected the 22 joints of HumanML3D (" + expected + "), got shape " +
                npy::shape_str(shp));
  convert_clip(opt, ws, out);
  return out.shape[0];
}

namespace {

batch::CorpusMapping mapping_for(Target to) {
  return to == Target::kJoints ? batch::CorpusMapping{corpus::kFeatureDir, corpus::kJointDir}
                               : batch::CorpusMapping{corpus::kJointDir, corpus::kFeatureDir};
}

std::string swap_left_right(const std::string& s) {
  // Mirrored clips' captions swap the words left and right, as the corpus does.
  std::string out;
  std::size_t i = 0;
  auto word_at = [&](const char* w, std::size_t n) {
    if (s.compare(i, n, w) != 0) return false;
    const bool before = i == 0 || !std::isalpha(static_cast<unsigned char>(s[i - 1]));
    const bool after = i + n >= s.size() || !std::isalpha(static_cast<unsigned char>(s[i + n]));
    return before && after;
  };
  while (i < s.size()) {
    if (word_at("left", 4)) {
      out += "right";
      i += 4;
    } else if (word_at("right", 5)) {
      out += "left";
      i += 5;
    } else {
      out += s[i++];
    }
  }
  return out;
}

// Copies a corpus root's captions, id lists and Mean/Std so that OUT is a HumanML3D root too.
void copy_metadata(const std::string& root, const std::string& out, bool mirror,
                   batch::Progress& prog) {
  const fs::path r(root), o(out);
  auto copy = [&](const fs::path& from, const fs::path& to, bool swap) {
    try {
      std::string text = files::read_text(from.string());
      if (swap) text = swap_left_right(text);
      files::write_atomic(to.string(), text);
    } catch (const Error& e) {
      prog.message("warning: metadata not copied: " + std::string(e.what()));
    }
  };
  std::error_code ec;
  if (fs::is_directory(r / corpus::kTextDir, ec)) {
    for (const auto& e : fs::directory_iterator(r / corpus::kTextDir, ec)) {
      const std::string n = e.path().filename().string();
      if (n.empty() || n[0] == '.' || e.path().extension() != ".txt") continue;
      copy(e.path(), o / corpus::kTextDir / ((mirror ? "M" : "") + n), mirror);
    }
  }
  if (mirror) return;  // id lists and Mean/Std describe the unmirrored corpus
  for (const char* split : corpus::kSplits) {
    const fs::path p = r / (std::string(split) + ".txt");
    if (fs::exists(p, ec)) copy(p, o / p.filename(), false);
  }
  for (const char* f : {"Mean.npy", "Std.npy"}) {
    if (!fs::exists(r / f, ec)) continue;
    try {
      std::vector<char> bytes;
      files::read_all((r / f).string(), bytes);
      files::write_atomic((o / f).string(), std::string_view(bytes.data(), bytes.size()));
    } catch (const Error& e) {
      prog.message("warning: metadata not copied: " + std::string(e.what()));
    }
  }
}

}  // namespace

ConvertPlan plan_convert(const ConvertJob& job) {
  ConvertPlan p;
  p.jobs = batch::plan(job.inputs, mapping_for(job.clip.to), job.clip.mirror ? "M" : "", &p.roots);
  return p;
}

batch::Summary run_convert(const ConvertJob& job) {
  return run_convert(job, plan_convert(job));
}

batch::Summary run_convert(const ConvertJob& job, ConvertPlan plan) {
  batch::RunOptions ro;
  ro.output = job.output;
  ro.threads = job.threads;
  ro.quiet = job.quiet;
  ro.skip_existing = job.skip_existing;
  ro.sync = job.sync;
  ro.shard = job.shard;
  ro.summary_path = job.summary_path;
  ro.label = "convert";
  ro.command =
      job.command_line.empty()
          ? std::string("convert --to ") + (job.clip.to == Target::kJoints ? "joints" : "features")
          : job.command_line;
  std::vector<ClipWorkspace> ws(static_cast<std::size_t>(batch::thread_count(job.threads)));
  std::vector<ClipOutput> clips(ws.size());
  const std::vector<std::string> roots = plan.roots;
  ClipOptions clip = job.clip;
  clip.keep_joints = false;  // only the output is written
  return batch::run(
      ro, std::move(plan.jobs),
      [&](const batch::Job& j, int w, batch::Output& out) {
        ClipWorkspace& cw = ws[static_cast<std::size_t>(w)];
        ClipOutput& co = clips[static_cast<std::size_t>(w)];
        convert_file(clip, j.input, cw, co);
        out.shape = co.shape;
        out.data.swap(co.data);
        out.warnings = co.warnings;
      },
      [&](batch::Progress& progress) {
        for (const std::string& root : roots)
          copy_metadata(root, job.output, job.clip.mirror, progress);
      });
}

}  // namespace h3d::converters
