#include "formats/batch.hpp"

#include <unistd.h>
#include <algorithm>
#include <csignal>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <map>
#include <thread>

#include <nlohmann/json.hpp>

#include "formats/error.hpp"
#include "formats/files.hpp"
#include "formats/npy.hpp"

namespace fs = std::filesystem;

namespace h3d::batch {
namespace {

std::string with_prefix(const std::string& rel, const std::string& prefix) {
  if (prefix.empty()) return rel;
  const fs::path p(rel);
  return (p.parent_path() / (prefix + p.filename().string())).string();
}

std::atomic<bool> g_interrupted{false};

extern "C" void on_signal(int sig) {
  if (g_interrupted.load()) {
    std::signal(sig, SIG_DFL);
    std::raise(sig);
    return;
  }
  g_interrupted.store(true);
}

std::string fmt_duration(double s) {
  if (!(s >= 0) || s > 359999) return "--:--";
  const long t = static_cast<long>(s + 0.5);
  char buf[32];
  if (t >= 3600)
    std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, (t / 60) % 60, t % 60);
  else
    std::snprintf(buf, sizeof buf, "%ld:%02ld", t / 60, t % 60);
  return buf;
}

}  // namespace

std::vector<Job> plan(const std::vector<std::string>& inputs, const CorpusMapping& mapping,
                      const std::string& prefix, std::vector<std::string>* roots) {
  return plan(inputs, mapping, prefix, roots, {".npy"}, "");
}

std::vector<Job> plan(const std::vector<std::string>& inputs, const CorpusMapping& mapping,
                      const std::string& prefix, std::vector<std::string>* roots,
                      const std::vector<std::string>& suffixes, const std::string& output_ext) {
  auto lower = [](std::string s) {
    for (char& c : s)
      if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
    return s;
  };
  const bool only_npy = suffixes.size() == 1 && suffixes[0] == ".npy";
  auto files_below = [&](const std::string& dir) {
    if (only_npy) return files::find_below(dir, ".npy");
    std::vector<std::string> out;
    for (const std::string& f : files::find_below(dir, "")) {
      const std::string n = lower(fs::path(f).filename().string());
      for (const std::string& s : suffixes) {
        const std::string ls = lower(s);
        if (n.size() > ls.size() && n.compare(n.size() - ls.size(), ls.size(), ls) == 0) {
          out.push_back(f);
          break;
        }
      }
    }
    return out;
  };
  auto renamed = [&](const std::string& rel) {
    if (output_ext.empty()) return rel;
    return fs::path(rel).replace_extension(output_ext).string();
  };
  std::vector<Job> jobs;
  std::map<std::string, std::string> taken;  // output_rel -> input
  auto add = [&](const std::string& input, const std::string& rel) {
    const std::string out = with_prefix(rel, prefix);
    auto [it, fresh] = taken.emplace(out, input);
    if (!fresh) {
      if (fs::weakly_canonical(it->second) == fs::weakly_canonical(input)) return;  // given twice
      throw Error("inputs " + it->second + " and " + input + " would both be written to " + out +
                  "; convert them in separate runs or pass their folder instead");
    }
    jobs.push_back({input, out});
  };
  for (const std::string& in : inputs) {
    if (!files::exists(in)) throw Error(in, "no such file or folder");
    if (files::is_directory(in)) {
      const std::string sub = mapping.from.empty() ? "" : (fs::path(in) / mapping.from).string();
      if (!sub.empty() && files::is_directory(sub)) {
        if (roots) roots->push_back(in);
        for (const std::string& f : files_below(sub))
          add(f, renamed((fs::path(mapping.to) / files::relative_to(f, sub)).string()));
      } else {
        for (const std::string& f : files_below(in)) add(f, renamed(files::relative_to(f, in)));
      }
    } else {
      add(in, renamed(fs::path(in).filename().string()));
    }
  }
  return jobs;
}

std::uint64_t stable_hash(const std::string& key) {
  std::uint64_t h = 14695981039346656037ull;  // the FNV-1a 64 offset basis
  for (unsigned char c : key) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

std::pair<int, int> parse_shard(const std::string& spec) {
  const auto slash = spec.find('/');
  try {
    // Digits only on both sides: std::stoi alone would also take " 1", "+1" or "-0".
    const bool digits_only = std::all_of(spec.begin(), spec.end(),
                                         [](char c) { return c == '/' || (c >= '0' && c <= '9'); });
    if (slash == std::string::npos || !digits_only) throw std::invalid_argument("not K/N");
    std::size_t a = 0, b = 0;
    const int k = std::stoi(spec.substr(0, slash), &a);
    const int n = std::stoi(spec.substr(slash + 1), &b);
    if (a != slash || b != spec.size() - slash - 1 || n < 1 || k < 0 || k >= n)
      throw std::invalid_argument("range");
    return {k, n};
  } catch (const std::exception&) {
    throw Error("--shard expects K/N with 0 <= K < N (e.g. 0/4), got '" + spec + "'");
  }
}

std::vector<Job> shard(const std::vector<Job>& jobs, int k, int n) {
  std::vector<Job> out;
  for (const Job& j : jobs)
    if (stable_hash(j.output_rel) % static_cast<std::uint64_t>(n) == static_cast<std::uint64_t>(k))
      out.push_back(j);
  return out;
}

int thread_count(int requested) {
  if (requested > 0) return requested;
  const unsigned hc = std::thread::hardware_concurrency();
  return hc == 0 ? 1 : static_cast<int>(hc);
}

void parallel_for(std::size_t n, int threads, const std::function<void(std::size_t, int)>& fn,
                  const std::atomic<bool>* stop) {
  std::atomic<std::size_t> next{0};
  auto worker = [&](int w) {
    for (;;) {
      if (stop && stop->load(std::memory_order_relaxed)) return;
      const std::size_t i = next.fetch_add(1);
      if (i >= n) return;
      fn(i, w);
    }
  };
  const int t = std::max(1, std::min<int>(threads, static_cast<int>(std::max<std::size_t>(n, 1))));
  if (t == 1) {
    worker(0);
    return;
  }
  std::vector<std::thread> pool;
  pool.reserve(static_cast<std::size_t>(t - 1));
  for (int w = 1; w < t; ++w) pool.emplace_back(worker, w);
  worker(0);
  for (auto& th : pool) th.join();
}

const std::atomic<bool>& interrupt_flag() {
  static const bool installed = [] {
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);
    return true;
  }();
  (void)installed;
  return g_interrupted;
}

const char* status_name(Result::Status s) {
  switch (s) {
    case Result::Status::kOk:
      return "ok";
    case Result::Status::kFailed:
      return "failed";
    case Result::Status::kSkipped:
      return "skipped";
    default:
      return "not_run";
  }
}

// --- Progress
// ------------------------------------------------------------------------------------------

Progress::Progress(std::size_t total, std::string label, bool quiet)
    : total_(total), label_(std::move(label)), quiet_(quiet), tty_(::isatty(2) == 1) {
  start_ = last_draw_ = std::chrono::steady_clock::now();
}

Progress::~Progress() {
  finish();
}

void Progress::tick(bool ok, std::size_t frames) {
  std::lock_guard<std::mutex> lock(mu_);
  ++done_;
  if (!ok) ++failed_;
  frames_ += frames;
  draw(false);
}

void Progress::message(const std::string& line) {
  std::lock_guard<std::mutex> lock(mu_);
  if (quiet_) return;
  if (tty_) std::fputs("\r\033[K", stderr);
  std::fputs(line.c_str(), stderr);
  std::fputc('\n', stderr);
  if (tty_) draw(true);
}

void Progress::finish() {
  std::lock_guard<std::mutex> lock(mu_);
  if (finished_) return;
  finished_ = true;
  if (quiet_) return;
  draw(true);
  if (tty_) std::fputc('\n', stderr);
  std::fflush(stderr);
}

void Progress::draw(bool force) {
  if (quiet_) return;
  const auto now = std::chrono::steady_clock::now();
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  const double rate = elapsed > 0 ? static_cast<double>(frames_) / elapsed : 0;
  const double eta =
      done_ > 0 ? elapsed * static_cast<double>(total_ - done_) / static_cast<double>(done_) : -1;
  if (tty_) {
    if (!force && done_ != total_ && now - last_draw_ < std::chrono::milliseconds(100)) return;
    last_draw_ = now;
    const int width = 30;
    const int filled = total_ ? static_cast<int>(width * done_ / total_) : width;
    std::string bar(static_cast<std::size_t>(filled), '#');
    bar.append(static_cast<std::size_t>(width - filled), '.');
    std::fprintf(stderr, "\r\033[K%s [%s] %zu/%zu %3d%%  %.0f frames/s  ETA %s", label_.c_str(),
                 bar.c_str(), done_, total_, total_ ? static_cast<int>(100 * done_ / total_) : 100,
                 rate, fmt_duration(eta).c_str());
    if (failed_) std::fprintf(stderr, "  (%zu failed)", failed_);
    std::fflush(stderr);
    return;
  }
  // Plain lines: one per 10% step (at most one a second), one every 10 s, and the last one.
  const std::size_t decile = total_ ? 10 * done_ / total_ : 10;
  const bool step = decile != last_decile_ && now - last_draw_ >= std::chrono::seconds(1);
  const bool time_due = now - last_draw_ >= std::chrono::seconds(10);
  if (!(force ? done_ != last_printed_ : (step || time_due))) return;
  last_decile_ = decile;
  last_draw_ = now;
  last_printed_ = done_;
  std::fprintf(stderr, "%s: %zu/%zu files (%d%%), %zu failed, %.0f frames/s, %.1f s elapsed\n",
               label_.c_str(), done_, total_, total_ ? static_cast<int>(100 * done_ / total_) : 100,
               failed_, rate, elapsed);
  std::fflush(stderr);
}

// --- The runner: what every batch command shares
// -------------------------------------------------------

Summary run(const RunOptions& opt, std::vector<Job> jobs, const WorkFn& work,
            const std::function<void(Progress&)>& after) {
  const auto t0 = std::chrono::steady_clock::now();
  int shard_k = 0, shard_n = 1;
  if (!opt.shard.empty()) {
    std::tie(shard_k, shard_n) = parse_shard(opt.shard);
    jobs = shard(jobs, shard_k, shard_n);
  }
  Summary summary;
  summary.command = opt.command;
  summary.shard = opt.shard;
  summary.results.resize(jobs.size());
  const int threads = thread_count(opt.threads);
  std::vector<Output> outs(static_cast<std::size_t>(threads));
  Progress progress(jobs.size(), opt.label, opt.quiet);
  const std::atomic<bool>& stop = interrupt_flag();
  auto fail = [&](Result& r, const std::string& why) {
    r.status = Result::Status::kFailed;
    r.error = why;
    if (!opt.quiet) progress.message("failed: " + r.error);
    progress.tick(false, 0);
  };
  parallel_for(
      jobs.size(), threads,
      [&](std::size_t i, int w) {
        Result& r = summary.results[i];
        r.input = jobs[i].input;
        const std::string out_path = (fs::path(opt.output) / jobs[i].output_rel).string();
        if (opt.skip_existing && files::exists(out_path)) {
          r.status = Result::Status::kSkipped;
          r.output = out_path;
          progress.tick(true, 0);
          return;
        }
        Output& out = outs[static_cast<std::size_t>(w)];
        out.extras.clear();
        out.warnings.clear();
        out.bytes.reset();
        try {
          try {
            work(jobs[i], w, out);
          } catch (const Error& e) {
            if (e.file().empty()) throw Error(r.input, e.what());
            throw;
          }
          // Extras first: the main output appears last, so its presence means the job is complete.
          for (const auto& [suffix, extra] : out.extras)
            files::write_atomic(out_path + suffix, extra, opt.sync);
          if (out.bytes) {
            files::write_atomic(out_path, *out.bytes, opt.sync);
          } else {
            thread_local std::string image;
            npy::encode(out.shape, out.data.data(), image);
            files::write_atomic(out_path, image, opt.sync);
          }
          r.status = Result::Status::kOk;
          r.output = out_path;
          r.frames = out.frames();
          r.warnings = out.warnings;
          for (const auto& wmsg : out.warnings)
            progress.message("warning: " + r.input + ": " + wmsg);
          progress.tick(true, r.frames);
        } catch (const Error& e) {
          fail(r, e.what());
        } catch (const std::bad_alloc&) {
          fail(r, r.input + ": out of memory");
        }
      },
      &stop);
  for (std::size_t i = 0; i < jobs.size(); ++i)
    if (summary.results[i].input.empty()) summary.results[i].input = jobs[i].input;  // not run
  if (shard_k == 0 && after) after(progress);
  progress.finish();
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!opt.summary_path.empty()) files::write_atomic(opt.summary_path, summary.to_json());
  return summary;
}

// --- Summary
// -------------------------------------------------------------------------------------------

std::size_t Summary::count(Result::Status s) const {
  return static_cast<std::size_t>(std::count_if(results.begin(), results.end(),
                                                [s](const Result& r) { return r.status == s; }));
}

std::size_t Summary::frames() const {
  std::size_t n = 0;
  for (const Result& r : results) n += r.frames;
  return n;
}

std::string Summary::to_json() const {
  nlohmann::ordered_json j;
  j["command"] = command;
  j["shard"] = shard;
  j["total"] = results.size();
  j["ok"] = count(Result::Status::kOk);
  j["failed"] = count(Result::Status::kFailed);
  j["skipped"] = count(Result::Status::kSkipped);
  j["not_run"] = count(Result::Status::kNotRun);
  j["frames"] = frames();
  j["seconds"] = seconds;
  auto& arr = j["results"] = nlohmann::ordered_json::array();
  for (const Result& r : results) {
    nlohmann::ordered_json e;
    e["input"] = r.input;
    e["status"] = status_name(r.status);
    e["output"] = r.output;
    e["frames"] = r.frames;
    if (!r.error.empty()) e["error"] = r.error;
    if (!r.warnings.empty()) e["warnings"] = r.warnings;
    arr.push_back(std::move(e));
  }
  // File names are bytes and need not be UTF-8: replace what is not, rather than throw.
  return j.dump(1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
}

Summary Summary::from_json_file(const std::string& path) {
  const std::string text = files::read_text(path);
  Summary s;
  try {
    const auto j = nlohmann::json::parse(text);
    s.command = j.at("command").get<std::string>();
    s.shard = j.value("shard", "");
    s.seconds = j.value("seconds", 0.0);
    for (const auto& e : j.at("results")) {
      Result r;
      r.input = e.at("input").get<std::string>();
      r.output = e.value("output", "");
      const std::string st = e.at("status").get<std::string>();
      r.status = st == "ok"        ? Result::Status::kOk
                 : st == "failed"  ? Result::Status::kFailed
                 : st == "skipped" ? Result::Status::kSkipped
                                   : Result::Status::kNotRun;
      r.error = e.value("error", "");
      if (e.contains("warnings")) r.warnings = e["warnings"].get<std::vector<std::string>>();
      r.frames = e.value("frames", std::size_t{0});
      s.results.push_back(std::move(r));
    }
  } catch (const nlohmann::json::exception& ex) {
    throw Error(path, std::string("not a summary written by h3d: ") + ex.what());
  }
  return s;
}

Summary Summary::merge(const std::vector<Summary>& parts) {
  Summary out;
  if (parts.empty()) return out;
  out.command = parts.front().command;
  std::map<std::string, Result> by_input;
  for (const Summary& p : parts) {
    if (p.command != out.command)
      throw Error("cannot merge summaries of different commands: '" + out.command + "' and '" +
                  p.command + "'");
    out.seconds = std::max(out.seconds, p.seconds);
    for (const Result& r : p.results) {
      auto it = by_input.find(r.input);
      if (it == by_input.end() || r.status == Result::Status::kOk ||
          it->second.status != Result::Status::kOk)
        by_input[r.input] = r;
    }
  }
  for (auto& [k, r] : by_input) out.results.push_back(std::move(r));
  return out;
}

std::string failure_list(const Summary& s, std::size_t max_listed) {
  std::string out;
  std::size_t listed = 0;
  for (const Result& r : s.results) {
    if (r.status != Result::Status::kFailed) continue;
    if (listed++ < max_listed) out += "failed: " + r.error + "\n";
  }
  if (listed > max_listed)
    out += "... and " + std::to_string(listed - max_listed) + " more failures (see --summary)\n";
  return out;
}

std::string summary_line(const Summary& s) {
  std::size_t warned = 0;
  for (const Result& r : s.results) warned += r.warnings.empty() ? 0 : 1;
  const std::size_t not_run = s.count(Result::Status::kNotRun);
  char line[256];
  std::snprintf(line, sizeof line, "%zu ok, %zu failed, %zu skipped", s.count(Result::Status::kOk),
                s.count(Result::Status::kFailed), s.count(Result::Status::kSkipped));
  std::string out = line;
  if (not_run) out += ", " + std::to_string(not_run) + " not run (interrupted)";
  std::snprintf(line, sizeof line, "; %zu frames in %.2f s", s.frames(), s.seconds);
  out += line;
  if (warned) out += "; " + std::to_string(warned) + " with warnings";
  return out + "\n";
}

}  // namespace h3d::batch
