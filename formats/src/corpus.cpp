#include "formats/corpus.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <mutex>
#include <set>

#include <nlohmann/json.hpp>

#include "formats/batch.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"

namespace fs = std::filesystem;

namespace h3d::corpus {
namespace {

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r\n");
  return s.substr(b, e - b + 1);
}

std::vector<std::string> split_lines(const std::string& text) {
  std::vector<std::string> lines;
  std::size_t pos = 0;
  while (pos <= text.size()) {
    const auto nl = text.find('\n', pos);
    if (nl == std::string::npos) {
      if (pos < text.size()) lines.push_back(text.substr(pos));
      break;
    }
    lines.push_back(text.substr(pos, nl - pos));
    pos = nl + 1;
  }
  for (auto& l : lines)
    if (!l.empty() && l.back() == '\r') l.pop_back();
  return lines;
}

double parse_seconds(const std::string& s, const std::string& name, std::size_t line,
                     const char* what) {
  const std::string t = trim(s);
  if (t == "nan" || t == "NaN") return 0.0;  // the corpus has a few; its loaders read them as 0
  std::size_t used = 0;
  double v = 0;
  try {
    v = std::stod(t, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (t.empty() || used != t.size() || !std::isfinite(v) || v < 0)
    throw Error(name, "line " + std::to_string(line) + ": " + what + " time '" + t +
                          "' is not a non-negative number of seconds");
  return v;
}

std::vector<std::string> ids_in(const fs::path& dir, const std::string& ext) {
  std::vector<std::string> ids;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return ids;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string n = e.path().filename().string();
    if (n.empty() || n[0] == '.') continue;
    if (e.path().extension() == ext && e.is_regular_file(ec))
      ids.push_back(e.path().stem().string());
  }
  std::sort(ids.begin(), ids.end());
  return ids;
}

}  // namespace

std::vector<std::string> read_id_list(const std::string& path) {
  const std::string text = files::read_text(path);
  std::vector<std::string> ids;
  std::size_t n = 0;
  for (const std::string& raw : split_lines(text)) {
    ++n;
    const std::string id = trim(raw);
    if (id.empty()) continue;
    if (id.find_first_of("/\\ \t") != std::string::npos || id == "." || id == "..")
      throw Error(path, "line " + std::to_string(n) + ": '" + id + "' is not a clip id");
    ids.push_back(id);
  }
  return ids;
}

std::vector<Caption> parse_captions(const std::string& text, const std::string& name) {
  std::vector<Caption> out;
  std::size_t n = 0;
  for (const std::string& raw : split_lines(text)) {
    ++n;
    if (trim(raw).empty()) continue;
    // caption#tokens#start#end; the caption itself may hold '#', so split from the right.
    const auto p3 = raw.rfind('#');
    const auto p2 = p3 == std::string::npos || p3 == 0 ? std::string::npos : raw.rfind('#', p3 - 1);
    const auto p1 = p2 == std::string::npos || p2 == 0 ? std::string::npos : raw.rfind('#', p2 - 1);
    if (p1 == std::string::npos)
      throw Error(name, "line " + std::to_string(n) +
                            ": expected 'caption#tokens#start#end' (4 fields separated by '#')");
    Caption c;
    c.text = trim(raw.substr(0, p1));
    if (c.text.empty()) throw Error(name, "line " + std::to_string(n) + ": empty caption");
    const std::string toks = raw.substr(p1 + 1, p2 - p1 - 1);
    std::size_t pos = 0;
    while (pos < toks.size()) {
      while (pos < toks.size() && toks[pos] == ' ') ++pos;
      if (pos >= toks.size()) break;
      auto sp = toks.find(' ', pos);
      if (sp == std::string::npos) sp = toks.size();
      const std::string tok = toks.substr(pos, sp - pos);
      const auto slash = tok.rfind('/');
      Token t;
      if (slash == std::string::npos) {
        t.word = tok;
      } else {
        t.word = tok.substr(0, slash);
        t.pos = tok.substr(slash + 1);
      }
      c.tokens.push_back(std::move(t));
      pos = sp;
    }
    c.start = parse_seconds(raw.substr(p2 + 1, p3 - p2 - 1), name, n, "start");
    c.end = parse_seconds(raw.substr(p3 + 1), name, n, "end");
    if (c.end != 0.0 && c.end < c.start)
      throw Error(name, "line " + std::to_string(n) + ": end time is before start time");
    out.push_back(std::move(c));
  }
  return out;
}

std::vector<Caption> read_captions(const std::string& path) {
  return parse_captions(files::read_text(path), path);
}

std::string format_caption(const Caption& c) {
  std::string toks;
  for (std::size_t i = 0; i < c.tokens.size(); ++i) {
    if (i) toks += ' ';
    toks += c.tokens[i].word;
    if (!c.tokens[i].pos.empty()) toks += "/" + c.tokens[i].pos;
  }
  auto num = [](double v) {
    std::string s = std::to_string(v);
    s.erase(s.find_last_not_of('0') + 1);
    if (!s.empty() && s.back() == '.') s += '0';
    return s;
  };
  return c.text + "#" + toks + "#" + num(c.start) + "#" + num(c.end);
}

Normalization make_normalization(std::vector<double> mean, std::vector<double> std,
                                 const std::string& mean_name, const std::string& std_name) {
  auto check = [](const std::vector<double>& v, const std::string& name) {
    if (v.empty()) throw Error(name, "expected a 1-d array (D,), got an empty one");
    for (std::size_t i = 0; i < v.size(); ++i)
      if (!std::isfinite(v[i])) throw Error(name, "entry " + std::to_string(i) + " is not finite");
  };
  check(mean, mean_name);
  check(std, std_name);
  if (mean.size() != std.size())
    throw Error(std_name, "has " + std::to_string(std.size()) + " entries but " + mean_name +
                              " has " + std::to_string(mean.size()));
  for (std::size_t i = 0; i < std.size(); ++i)
    if (!(std[i] > 0))
      throw Error(std_name, "entry " + std::to_string(i) + " is " + std::to_string(std[i]) +
                                ", a standard deviation must be > 0");
  Normalization n;
  n.mean = std::move(mean);
  n.std = std::move(std);
  return n;
}

Normalization load_normalization(const std::string& mean_path, const std::string& std_path) {
  auto load_vec = [](const std::string& path) {
    npy::Array<double> a = npy::load<double>(path);
    if (a.rank() != 1 || a.size() == 0)
      throw Error(path, "expected a 1-d array (D,), got shape " + npy::shape_str(a.shape));
    return a.data;
  };
  // The mean first, wholly (loaded and checked), then the std: the error names the first bad one.
  std::vector<double> mean = load_vec(mean_path);
  for (std::size_t i = 0; i < mean.size(); ++i)
    if (!std::isfinite(mean[i]))
      throw Error(mean_path, "entry " + std::to_string(i) + " is not finite");
  std::vector<double> sd = load_vec(std_path);
  return make_normalization(std::move(mean), std::move(sd), mean_path, std_path);
}

std::vector<std::string> clip_ids(const std::string& root, const std::string& split) {
  if (!is_root(root))
    throw Error(root, std::string("not a HumanML3D root (no ") + kFeatureDir + "/ or " +
                          kJointDir + "/)");
  const std::string list = (fs::path(root) / (split + ".txt")).string();
  if (files::exists(list) || split != "all") {
    if (!files::exists(list)) throw Error(list, "no such split list");
    return read_id_list(list);
  }
  std::set<std::string> ids;
  for (const char* dir : {kFeatureDir, kJointDir}) {
    const fs::path d = fs::path(root) / dir;
    if (!files::is_directory(d.string())) continue;
    std::error_code ec;
    for (fs::directory_iterator it(d, ec), end; !ec && it != end; it.increment(ec))
      if (it->path().extension() == ".npy" && !files::is_temporary_name(it->path().filename()))
        ids.insert(it->path().stem().string());
    if (ec) throw Error(d.string(), "cannot list: " + ec.message());
  }
  return {ids.begin(), ids.end()};
}

std::string clip_array_problem(const npy::Array<float>& a, bool features) {
  const bool shape_ok = features ? (a.rank() == 2 && a.dim(1) >= 11 && (a.dim(1) + 1) % 12 == 0)
                                 : (a.rank() == 3 && a.dim(2) == 3 && a.dim(1) >= 1);
  if (!shape_ok)
    return std::string("bad shape ") + npy::shape_str(a.shape) + ", expected " +
           (features ? "(T, 263)" : "(T, 22, 3)");
  if (a.dim(0) == 0) return "empty clip (0 frames)";
  const std::size_t row = a.size() / a.dim(0);
  for (std::size_t k = 0; k < a.size(); ++k)
    if (!std::isfinite(a.data[k]))
      return std::string(std::isnan(a.data[k]) ? "contains NaN" : "contains infinity") +
             " (first at frame " + std::to_string(k / row) + ")";
  return "";
}

ClipData load_clip(const std::string& root, const std::string& id) {
  ClipData c;
  c.id = id;
  const fs::path r(root);
  std::vector<char> scratch;
  auto load = [&](const char* dir, bool features, npy::Array<float>& a) {
    const std::string path = (r / dir / (id + ".npy")).string();
    if (!files::exists(path)) return false;
    npy::load(path, a, scratch);
    const std::string problem = clip_array_problem(a, features);
    if (!problem.empty()) throw Error(path, problem);
    return true;
  };
  c.has_features = load(kFeatureDir, true, c.features);
  c.has_joints = load(kJointDir, false, c.joints);
  if (!c.has_features && !c.has_joints)
    throw Error(root, "clip '" + id + "' has neither " + kFeatureDir + "/" + id + ".npy nor " +
                          kJointDir + "/" + id + ".npy");
  const std::string text = (r / kTextDir / (id + ".txt")).string();
  if (files::exists(text)) c.captions = read_captions(text);
  return c;
}

bool is_root(const std::string& dir) {
  return files::is_directory((fs::path(dir) / kFeatureDir).string()) ||
         files::is_directory((fs::path(dir) / kJointDir).string());
}

std::size_t CheckReport::errors() const {
  return static_cast<std::size_t>(
      std::count_if(findings.begin(), findings.end(),
                    [](const Finding& f) { return f.level == Finding::Level::kError; }));
}

std::size_t CheckReport::warnings() const {
  return static_cast<std::size_t>(
      std::count_if(findings.begin(), findings.end(),
                    [](const Finding& f) { return f.level == Finding::Level::kWarning; }));
}

namespace {
const char* level_name(Finding::Level l) {
  return l == Finding::Level::kError ? "error" : l == Finding::Level::kWarning ? "warning" : "info";
}
}  // namespace

std::string CheckReport::to_json() const {
  nlohmann::ordered_json j;
  j["root"] = root;
  j["feature_files"] = feature_files;
  j["joint_files"] = joint_files;
  j["text_files"] = text_files;
  j["frames"] = frames;
  j["captions"] = captions;
  j["errors"] = errors();
  j["warnings"] = warnings();
  auto& arr = j["findings"] = nlohmann::ordered_json::array();
  for (const Finding& f : findings)
    arr.push_back({{"level", level_name(f.level)}, {"file", f.file}, {"message", f.message}});
  // File names are bytes and need not be UTF-8: replace what is not, rather than throw.
  return j.dump(1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
}

std::string CheckReport::to_text(std::size_t max_listed) const {
  std::string out;
  std::size_t n = 0;
  for (const Finding& f : findings) {
    if (n++ >= max_listed) {
      out += "... and " + std::to_string(findings.size() - max_listed) + " more (see --json)\n";
      break;
    }
    out += std::string(level_name(f.level)) + ": " + (f.file.empty() ? "" : f.file + ": ") +
           f.message + "\n";
  }
  out += root + ": " + std::to_string(feature_files) + " feature files, " +
         std::to_string(joint_files) + " joint files, " + std::to_string(text_files) +
         " caption files, " + std::to_string(frames) + " frames, " + std::to_string(captions) +
         " captions; " + std::to_string(errors()) + " errors, " + std::to_string(warnings()) +
         " warnings\n";
  return out;
}

CheckReport check(const std::string& root, int threads) {
  CheckReport rep;
  rep.root = root;
  if (!files::is_directory(root)) {
    rep.findings.push_back({Finding::Level::kError, root, "is not a folder"});
    return rep;
  }
  const fs::path r(root);
  auto add = [&rep](Finding::Level l, const std::string& file, const std::string& msg) {
    rep.findings.push_back({l, file, msg});
  };
  const bool has_vecs = fs::is_directory(r / kFeatureDir),
             has_joints = fs::is_directory(r / kJointDir);
  if (!has_vecs && !has_joints)
    add(Finding::Level::kError, root,
        std::string("has neither ") + kFeatureDir + "/ nor " + kJointDir + "/");
  const auto vec_ids = ids_in(r / kFeatureDir, ".npy");
  const auto joint_ids = ids_in(r / kJointDir, ".npy");
  const auto text_ids = ids_in(r / kTextDir, ".txt");
  rep.feature_files = vec_ids.size();
  rep.joint_files = joint_ids.size();
  rep.text_files = text_ids.size();
  const std::set<std::string> vs(vec_ids.begin(), vec_ids.end()),
      js(joint_ids.begin(), joint_ids.end()), ts(text_ids.begin(), text_ids.end());

  // Pairs.
  if (has_vecs && has_joints) {
    for (const auto& id : vec_ids)
      if (!js.count(id))
        add(Finding::Level::kError, (r / kFeatureDir / (id + ".npy")).string(),
            std::string("has no ") + kJointDir + "/" + id + ".npy");
    for (const auto& id : joint_ids)
      if (!vs.count(id))
        add(Finding::Level::kError, (r / kJointDir / (id + ".npy")).string(),
            std::string("has no ") + kFeatureDir + "/" + id + ".npy");
  }
  std::set<std::string> clip_ids(vs);
  clip_ids.insert(js.begin(), js.end());
  if (fs::is_directory(r / kTextDir)) {
    for (const auto& id : clip_ids)
      if (!ts.count(id))
        add(Finding::Level::kWarning, id, std::string("has no ") + kTextDir + "/" + id + ".txt");
  }

  // Mean/Std.
  std::size_t norm_dim = 0;
  const bool has_mean = fs::exists(r / "Mean.npy"), has_std = fs::exists(r / "Std.npy");
  if (has_mean != has_std) {
    add(Finding::Level::kError, (r / (has_mean ? "Mean.npy" : "Std.npy")).string(),
        std::string("has no partner ") + (has_mean ? "Std.npy" : "Mean.npy"));
  } else if (has_mean) {
    try {
      norm_dim = load_normalization((r / "Mean.npy").string(), (r / "Std.npy").string()).dim();
    } catch (const Error& e) {
      add(Finding::Level::kError, e.file(), e.problem());
    }
  }

  // Splits.
  for (const char* split : kSplits) {
    const fs::path p = r / (std::string(split) + ".txt");
    if (!fs::exists(p)) continue;
    try {
      std::size_t missing = 0;
      std::string first;
      for (const auto& id : read_id_list(p.string())) {
        if (clip_ids.count(id)) continue;
        if (missing++ == 0) first = id;
      }
      if (missing)
        add(Finding::Level::kError, p.string(),
            std::to_string(missing) + " ids have no clip file (first: " + first + ")");
    } catch (const Error& e) {
      add(Finding::Level::kError, e.file(), e.problem());
    }
  }
  if (fs::exists(r / "all.txt")) {
    try {
      const auto all = read_id_list((r / "all.txt").string());
      const std::set<std::string> as(all.begin(), all.end());
      std::size_t n = 0;
      for (const auto& id : clip_ids) n += as.count(id) ? 0 : 1;
      if (n)
        add(Finding::Level::kInfo, (r / "all.txt").string(),
            std::to_string(n) + " clips are not listed");
    } catch (const Error&) {  // reported above
    }
  }

  // Per-file content, in parallel.
  struct FileCheck {
    std::string path;
    bool features;
    std::string id;
    std::size_t frames = 0;
    std::size_t joints = 0;
    std::vector<Finding> found;
  };
  std::vector<FileCheck> checks;
  for (const auto& id : vec_ids)
    checks.push_back({(r / kFeatureDir / (id + ".npy")).string(), true, id, 0, 0, {}});
  for (const auto& id : joint_ids)
    checks.push_back({(r / kJointDir / (id + ".npy")).string(), false, id, 0, 0, {}});
  std::vector<std::vector<char>> scratch(static_cast<std::size_t>(batch::thread_count(threads)));
  std::vector<npy::Array<float>> arrays(scratch.size());
  batch::parallel_for(checks.size(), batch::thread_count(threads), [&](std::size_t i, int w) {
    FileCheck& c = checks[i];
    auto& a = arrays[static_cast<std::size_t>(w)];
    try {
      npy::load(c.path, a, scratch[static_cast<std::size_t>(w)]);
    } catch (const Error& e) {
      c.found.push_back({Finding::Level::kError, c.path, e.problem()});
      return;
    }
    const std::string problem = clip_array_problem(a, c.features);
    if (problem.rfind("bad shape", 0) != 0) {  // a clip's shape: its frames count, NaN or not
      c.frames = a.dim(0);
      c.joints = c.features ? (a.dim(1) + 1) / 12 : a.dim(1);
    }
    if (!problem.empty()) c.found.push_back({Finding::Level::kError, c.path, problem});
  });
  std::map<std::string, std::size_t> vec_frames, joint_frames;
  std::size_t joints_seen = 0, short_or_long = 0;
  for (auto& c : checks) {
    for (auto& f : c.found) rep.findings.push_back(std::move(f));
    if (c.frames == 0) continue;
    (c.features ? vec_frames : joint_frames)[c.id] = c.frames;
    if (c.features) {
      rep.frames += c.frames;
      if (c.frames < 40 || c.frames >= 200) ++short_or_long;
      if (norm_dim && norm_dim != 12 * c.joints - 1)
        add(Finding::Level::kError, c.path,
            "has " + std::to_string(12 * c.joints - 1) + " feature columns but Mean.npy has " +
                std::to_string(norm_dim));
    } else {
      if (joints_seen == 0) joints_seen = c.joints;
      if (c.joints != joints_seen)
        add(Finding::Level::kError, c.path,
            "has " + std::to_string(c.joints) + " joints where other clips have " +
                std::to_string(joints_seen));
    }
  }
  for (const auto& [id, tf] : vec_frames) {
    auto it = joint_frames.find(id);
    if (it != joint_frames.end() && it->second != tf)
      add(Finding::Level::kWarning, (r / kJointDir / (id + ".npy")).string(),
          "has " + std::to_string(it->second) + " frames but its features have " +
              std::to_string(tf));
  }
  if (short_or_long)
    add(Finding::Level::kInfo, (r / kFeatureDir).string(),
        std::to_string(short_or_long) +
            " clips are outside the 40..199 frames training loaders keep");

  // Captions.
  for (const auto& id : text_ids) {
    const std::string p = (r / kTextDir / (id + ".txt")).string();
    try {
      const auto caps = read_captions(p);
      if (caps.empty()) add(Finding::Level::kError, p, "has no caption");
      rep.captions += caps.size();
    } catch (const Error& e) {
      add(Finding::Level::kError, e.file(), e.problem());
    }
  }
  return rep;
}

}  // namespace h3d::corpus
