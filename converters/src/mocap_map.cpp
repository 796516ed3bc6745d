// Joint map files: parsing, the built-in maps' folder, --map resolution.

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <sstream>

#include "converters/mocap.hpp"
#include "converters/skeleton.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"


namespace fs = std::filesystem;

namespace h3d::converters {

namespace {

std::string fmt_number(double v) {
  std::ostringstream s;
  s.precision(6);
  s << v;
  return s.str();
}

std::string quoted(const std::string& n) {
  const bool plain = !n.empty() && n.find_first_of(" \t\"#|") == std::string::npos && n != "mix" &&
                     n != "along" && n != "require";
  return plain ? n : "\"" + n + "\"";
}

struct Token {
  std::string text;
  bool quoted = false;
};

// Splits a line into tokens: whitespace separates, "|" is a token of its own, "..." quotes a name
// (no escapes), "#" starts a comment.
std::vector<Token> tokenize(const std::string& line, const std::string& name, int ln) {
  std::vector<Token> out;
  std::size_t i = 0;
  while (i < line.size()) {
    const char c = line[i];
    if (c == ' ' || c == '\t' || c == '\r') {
      ++i;
    } else if (c == '#') {
      break;
    } else if (c == '|') {
      out.push_back({"|", false});
      ++i;
    } else if (c == '"') {
      const std::size_t close = line.find('"', i + 1);
      if (close == std::string::npos)
        throw Error(name, "line " + std::to_string(ln) + ": unterminated quoted name");
      out.push_back({line.substr(i + 1, close - i - 1), true});
      i = close + 1;
    } else {
      std::size_t j = i;
      while (j < line.size() && line[j] != ' ' && line[j] != '\t' && line[j] != '\r' &&
             line[j] != '|' && line[j] != '#' && line[j] != '"')
        ++j;
      out.push_back({line.substr(i, j - i), false});
      i = j;
    }
  }
  return out;
}

double parse_weight(const Token& t, const std::string& name, int ln, const char* what) {
  char* end = nullptr;
  const double v = std::strtod(t.text.c_str(), &end);
  if (t.quoted || t.text.empty() || *end != '\0' || !std::isfinite(v) || v < 0 || v > 1)
    throw Error(name, "line " + std::to_string(ln) + ": " + what +
                          " must be a number in [0, 1], got '" + t.text + "'");
  return v;
}

}  // namespace

std::string JointMapTerm::str() const {
  switch (kind) {
    case Kind::kNode:
      return quoted(a);
    case Kind::kMix:
      return "mix " + quoted(a) + " " + quoted(b) + " " + fmt_number(w);
    default:
      return "along " + quoted(a) + " " + quoted(b) + " " + fmt_number(w);
  }
}

JointMap parse_joint_map(const std::string& text, const std::string& name) {
  const Skeleton& sk = Skeleton::humanml3d();
  JointMap m;
  m.name = name;
  std::array<int, 22> defined_at{};
  std::istringstream in(text);
  std::string line;
  int ln = 0;
  while (std::getline(in, line)) {
    ++ln;
    const std::vector<Token> tok = tokenize(line, name, ln);
    if (tok.empty()) continue;
    const std::string where = "line " + std::to_string(ln) + ": ";
    if (!tok[0].quoted && tok[0].text == "require") {
      if (tok.size() < 2) throw Error(name, where + "'require' needs at least one node name");
      for (std::size_t i = 1; i < tok.size(); ++i) {
        if (tok[i].text == "|" && !tok[i].quoted)
          throw Error(name, where + "'require' takes node names only");
        m.required.push_back(tok[i].text);
      }
      continue;
    }
    const int j = sk.find(tok[0].text);
    if (j < 0 || tok[0].quoted)
      throw Error(name, where + "unknown HumanML3D joint '" + tok[0].text +
                            "' (expected one of pelvis, left_hip, ..., right_wrist, or 'require')");
    if (defined_at[static_cast<std::size_t>(j)])
      throw Error(name, where + "joint '" + tok[0].text + "' is already mapped on line " +
                            std::to_string(defined_at[static_cast<std::size_t>(j)]));
    defined_at[static_cast<std::size_t>(j)] = ln;
    std::vector<JointMapTerm>& rules = m.rules[static_cast<std::size_t>(j)];
    std::size_t i = 1;
    for (;;) {
      if (i >= tok.size() || (tok[i].text == "|" && !tok[i].quoted))
        throw Error(name, where + "joint '" + tok[0].text +
                              "': expected a node name, 'mix A B W' or 'along A B F'");
      JointMapTerm t;
      const std::string& kw = tok[i].text;
      if (!tok[i].quoted && (kw == "mix" || kw == "along")) {
        if (i + 3 >= tok.size())
          throw Error(name, where + "'" + kw + "' needs two node names and a number");
        for (std::size_t k = i + 1; k <= i + 2; ++k)
          if (tok[k].text == "|" && !tok[k].quoted)
            throw Error(name, where + "'" + kw + "' needs two node names and a number");
        t.kind = kw == "mix" ? JointMapTerm::Kind::kMix : JointMapTerm::Kind::kAlong;
        t.a = tok[i + 1].text;
        t.b = tok[i + 2].text;
        t.w = parse_weight(tok[i + 3], name, ln, kw == "mix" ? "the mix weight" : "the fraction");
        i += 4;
      } else {
        t.a = kw;
        i += 1;
      }
      if (t.a.empty() || (t.kind != JointMapTerm::Kind::kNode && t.b.empty()))
        throw Error(name, where + "empty node name");
      rules.push_back(t);
      if (i == tok.size()) break;
      if (tok[i].text != "|" || tok[i].quoted)
        throw Error(name,
                    where + "unexpected '" + tok[i].text + "' (alternatives are separated by '|')");
      ++i;
    }
  }
  std::string missing;
  for (std::size_t j = 0; j < sk.joints(); ++j)
    if (m.rules[j].empty()) missing += (missing.empty() ? "" : ", ") + sk.names[j];
  if (!missing.empty()) throw Error(name, "joints not mapped: " + missing);
  return m;
}

JointMap load_joint_map(const std::string& path) {
  return parse_joint_map(files::read_text(path), path);
}

std::string default_joint_map_dir() {
  return (fs::path(files::data_dir()) / "joint_maps").string();
}

std::vector<std::string> builtin_joint_map_names() {
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(default_joint_map_dir(), ec)) {
    const std::string n = e.path().filename().string();
    if (n.empty() || n[0] == '.' || e.path().extension() != ".map") continue;
    names.push_back(e.path().stem().string());
  }
  std::sort(names.begin(), names.end());
  return names;
}

std::vector<JointMap> resolve_joint_maps(const std::string& spec, bool* auto_select) {
  const std::vector<std::string> builtin = builtin_joint_map_names();
  auto load_builtin = [](const std::string& n) {
    JointMap m = load_joint_map((fs::path(default_joint_map_dir()) / (n + ".map")).string());
    m.name = n;
    return m;
  };
  std::vector<JointMap> out;
  if (auto_select) *auto_select = false;
  if (spec == "auto") {
    if (builtin.empty())
      throw Error(default_joint_map_dir(),
                  "no built-in joint maps (*.map) found (set H3D_DATA to the data folder)");
    for (const std::string& n : builtin) out.push_back(load_builtin(n));
    if (auto_select) *auto_select = true;
    return out;
  }
  if (std::find(builtin.begin(), builtin.end(), spec) != builtin.end()) {
    out.push_back(load_builtin(spec));
    return out;
  }
  if (files::exists(spec) && !files::is_directory(spec)) {
    out.push_back(load_joint_map(spec));
    return out;
  }
  std::string list;
  for (const std::string& n : builtin) list += (list.empty() ? "" : ", ") + n;
  throw Error("unknown joint map '" + spec + "': not a built-in map (" +
              (list.empty() ? std::string("none found in ") + default_joint_map_dir() : list) +
              ") nor a map file");
}

}  // namespace h3d::converters
