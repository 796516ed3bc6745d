// inspect_bvh: the checks of a BVH file that assimp's reader does not make.

#include <charconv>
#include <cmath>
#include <string_view>

#include "converters/mocap.hpp"
#include "formats/error.hpp"

namespace h3d::converters {

namespace {

bool parse_number(std::string_view s, double& v) {
  if (!s.empty() && s[0] == '+') s.remove_prefix(1);
  if (s.empty()) return false;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

// Tokens of the hierarchy with their line numbers; "{" and "}" are tokens of their own.
class Lexer {
 public:
  Lexer(const std::string& text, const std::string& name) : t_(text), name_(name) {}

  std::string_view next() {
    skip_space();
    if (pos_ >= t_.size()) return {};
    const std::size_t b = pos_;
    if (t_[pos_] == '{' || t_[pos_] == '}') return std::string_view(t_).substr(pos_++, 1);
    while (pos_ < t_.size() && !is_space(t_[pos_]) && t_[pos_] != '{' && t_[pos_] != '}') ++pos_;
    return std::string_view(t_).substr(b, pos_ - b);
  }
  int line() const { return line_; }
  std::size_t pos() const { return pos_; }
  [[noreturn]] void fail(const std::string& what) const {
    throw Error(name_, "line " + std::to_string(line_) + ": " + what);
  }
  std::string_view expect_token(const char* what) {
    const std::string_view s = next();
    if (s.empty()) fail(std::string("unexpected end of file, expected ") + what);
    return s;
  }
  double number(const char* what) {
    const std::string_view s = expect_token(what);
    double v = 0;
    if (!parse_number(s, v))
      fail(std::string("expected ") + what + ", found '" + std::string(s) + "'");
    if (!std::isfinite(v)) fail(std::string(what) + " is not finite ('" + std::string(s) + "')");
    return v;
  }
  // Rest of the current line must be blank.
  void end_of_line(const char* after) {
    while (pos_ < t_.size() && t_[pos_] != '\n') {
      if (!is_space(t_[pos_])) fail(std::string("unexpected text after ") + after);
      ++pos_;
    }
  }

 private:
  static bool is_space(char c) {
    return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v';
  }
  void skip_space() {
    while (pos_ < t_.size() && is_space(t_[pos_])) {
      if (t_[pos_] == '\n') ++line_;
      ++pos_;
    }
  }
  const std::string& t_;
  const std::string& name_;
  std::size_t pos_ = 0;
  int line_ = 1;
};

void read_offset(Lexer& lx) {
  for (int k = 0; k < 3; ++k) lx.number("an OFFSET value");
}

void read_joint(Lexer& lx, BvhInfo& info, const std::string& kind, int depth) {
  if (depth > 1000) lx.fail("hierarchy nested too deeply");
  const std::string_view name = lx.expect_token("a joint name");
  if (name == "{" || name == "}") lx.fail("expected a name after " + kind);
  const std::string jname(name);
  if (lx.expect_token("'{'") != "{")
    lx.fail("expected '{' after " + kind + " " + jname + " (joint names cannot contain spaces)");
  const std::size_t idx = info.joints.size();
  info.joints.push_back(jname);
  info.channels.emplace_back();
  bool have_offset = false, have_channels = false;
  for (;;) {
    const std::string_view tok = lx.expect_token("'}'");
    if (tok == "}") break;
    if (tok == "OFFSET") {
      if (have_offset) lx.fail("joint " + jname + " has two OFFSET lines");
      have_offset = true;
      read_offset(lx);
    } else if (tok == "CHANNELS") {
      if (have_channels) lx.fail("joint " + jname + " has two CHANNELS lines");
      have_channels = true;
      const std::string_view n = lx.expect_token("a channel count");
      double v = 0;
      if (!parse_number(n, v) || v != std::floor(v) || v < 0 || v > 6)
        lx.fail("joint " + jname + ": the channel count must be an integer from 0 to 6, found '" +
                std::string(n) + "'");
      int positions = 0, rotations = 0;
      unsigned seen = 0;
      for (int k = 0; k < static_cast<int>(v); ++k) {
        const std::string_view c = lx.expect_token("a channel name");
        static const char* kNames[] = {"Xposition", "Yposition", "Zposition",
                                       "Xrotation", "Yrotation", "Zrotation"};
        int which = -1;
        for (int q = 0; q < 6; ++q)
          if (c == kNames[q]) which = q;
        if (which < 0)
          lx.fail("joint " + jname + ": unknown channel '" + std::string(c) +
                  "' (BVH channels are Xposition Yposition Zposition Xrotation Yrotation "
                  "Zrotation; the CHANNELS count says " +
                  std::to_string(static_cast<int>(v)) + ")");
        if (seen & (1u << which))
          lx.fail("joint " + jname + ": channel " + std::string(c) + " twice");
        seen |= 1u << which;
        (which < 3 ? positions : rotations)++;
        info.channels[idx].emplace_back(c);
      }
      // assimp reads position channels only from joints that have all six channels.
      if (positions > 0 && !(positions == 3 && rotations == 3))
        lx.fail("joint " + jname +
                ": position channels are supported only together with all "
                "three rotations (CHANNELS 6)");
      info.total_channels += static_cast<std::size_t>(v);
    } else if (tok == "JOINT") {
      read_joint(lx, info, "JOINT", depth + 1);
    } else if (tok == "End") {
      if (lx.expect_token("'Site'") != "Site") lx.fail("expected 'End Site'");
      if (lx.expect_token("'{'") != "{") lx.fail("expected '{' after End Site");
      bool off = false;
      for (;;) {
        const std::string_view t = lx.expect_token("'}'");
        if (t == "}") break;
        if (t != "OFFSET" || off)
          lx.fail("an End Site holds one OFFSET only, found '" + std::string(t) + "'");
        off = true;
        read_offset(lx);
      }
    } else if (tok == "ROOT") {
      lx.fail("ROOT inside joint " + jname);
    } else {
      lx.fail("unknown keyword '" + std::string(tok) + "' in joint " + jname);
    }
  }
  if (!have_offset) lx.fail("joint " + jname + " has no OFFSET");
}

}  // namespace

BvhInfo inspect_bvh(const std::string& text, const std::string& name) {
  BvhInfo info;
  Lexer lx(text, name);
  if (text.find_first_not_of(" \t\r\n") == std::string::npos)
    throw Error(name, "the file is empty");
  if (lx.next() != "HIERARCHY") lx.fail("not a BVH file: expected 'HIERARCHY' first");
  if (lx.next() != "ROOT") lx.fail("expected 'ROOT' after HIERARCHY");
  read_joint(lx, info, "ROOT", 0);
  const std::string_view m = lx.next();
  if (m == "ROOT") lx.fail("several ROOT skeletons in one file are not supported");
  if (m != "MOTION")
    lx.fail("expected 'MOTION' after the hierarchy, found '" + std::string(m) + "'");
  if (lx.next() != "Frames:") lx.fail("expected 'Frames:' after MOTION");
  const std::string_view fs = lx.expect_token("the frame count");
  double nf = 0;
  if (!parse_number(fs, nf) || nf != std::floor(nf) || nf < 0 || nf > 1e9)
    lx.fail("the frame count must be a whole number, found '" + std::string(fs) + "'");
  if (nf == 0) lx.fail("the file has no frames (Frames: 0)");
  info.frames = static_cast<std::size_t>(nf);
  if (lx.next() != "Frame" || lx.next() != "Time:") lx.fail("expected 'Frame Time:' after Frames");
  info.frame_time = lx.number("the frame time");
  if (!(info.frame_time > 0)) lx.fail("the frame time must be positive");
  lx.end_of_line("the frame time");

  // Data: one line per frame, as many numbers as channels.
  const std::size_t n = info.total_channels;
  std::size_t pos = lx.pos();
  if (pos < text.size() && text[pos] == '\n') ++pos;
  int line = lx.line();  // incremented before each data line
  std::size_t frame = 0;
  bool first_integral = true, second_integral = true;
  // Which value columns are rotations (for the reference-pose test).
  std::vector<char> is_rot;
  std::vector<std::string> column;  // "joint Xrotation" per value
  for (std::size_t jn = 0; jn < info.channels.size(); ++jn)
    for (const auto& c : info.channels[jn]) {
      is_rot.push_back(c[1] == 'r');
      column.push_back(info.joints[jn] + " " + c);
    }
  while (pos < text.size()) {
    std::size_t eol = text.find('\n', pos);
    if (eol == std::string::npos) eol = text.size();
    ++line;
    const std::string_view l(text.data() + pos, eol - pos);
    pos = eol + 1;
    std::size_t i = 0, count = 0;
    bool blank = true;
    while (i < l.size()) {
      while (i < l.size() && (l[i] == ' ' || l[i] == '\t' || l[i] == '\r')) ++i;
      if (i >= l.size()) break;
      std::size_t j = i;
      while (j < l.size() && l[j] != ' ' && l[j] != '\t' && l[j] != '\r') ++j;
      blank = false;
      double v = 0;
      const std::string_view tok = l.substr(i, j - i);
      if (count < n) {
        if (!parse_number(tok, v))
          throw Error(name, "line " + std::to_string(line) + ": frame " + std::to_string(frame) +
                                ": '" + std::string(tok) + "' is not a number");
        if (!std::isfinite(v))
          throw Error(name, "line " + std::to_string(line) + ": frame " + std::to_string(frame) +
                                ": value " + std::to_string(count + 1) + " (" + column[count] +
                                ") is " + (std::isnan(v) ? "NaN" : "infinite"));
        if (frame < 2 && is_rot[count] && v != std::floor(v))
          (frame == 0 ? first_integral : second_integral) = false;
      }
      ++count;
      i = j;
    }
    if (blank) continue;
    if (frame >= info.frames)
      throw Error(name, "line " + std::to_string(line) + ": more data lines than the " +
                            std::to_string(info.frames) + " frames declared");
    if (count != n)
      throw Error(name, "line " + std::to_string(line) + ": frame " + std::to_string(frame) +
                            " has " + std::to_string(count) + " values, the hierarchy has " +
                            std::to_string(n) + " channels");
    ++frame;
  }
  if (frame < info.frames)
    throw Error(name, "truncated: " + std::to_string(info.frames) + " frames declared, " +
                          std::to_string(frame) + " data lines found");
  info.integral_first_frame = info.frames >= 2 && first_integral && !second_integral;
  return info;
}

}  // namespace h3d::converters
