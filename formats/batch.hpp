#pragma once
/// @file
/// @brief The plumbing every batch command shares: planning inputs into jobs, stable sharding,
/// a parallel loop, progress display, per-file results and JSON summaries that merge across shards.

#include <atomic>
#include <chrono>
#include <cstddef>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

namespace h3d::batch {

/// @brief One unit of work: an input file and the output path it becomes (relative to the output
/// root).
struct Job {
  std::string input;
  std::string output_rel;
};

/// @brief How a folder input that is a HumanML3D root maps onto the output (e.g. "new_joint_vecs"
/// -> "new_joints"). Empty `from` disables corpus-root handling.
struct CorpusMapping {
  std::string from;  ///< sub-folder read below a root
  std::string to;    ///< sub-folder written below the output
};

/// @brief Expands command-line inputs into jobs, in a deterministic order.
///
/// A file `a/b.npy` becomes `b.npy`; a folder becomes every `*.npy` below it, with its relative
/// path kept; a HumanML3D root (a folder holding `mapping.from`) becomes `mapping.from/*.npy`
/// written to `mapping.to/`. `prefix` is put before each output's file name (the "M" of mirrored
/// clips).
/// @param roots receives the corpus roots found (for copying their metadata).
/// @throws h3d::Error when an input does not exist or two inputs would write the same output.
std::vector<Job> plan(const std::vector<std::string>& inputs, const CorpusMapping& mapping,
                      const std::string& prefix, std::vector<std::string>* roots = nullptr);

/// @brief plan() for inputs that are not `.npy` files (e.g. motion capture): a folder becomes every
/// file below it whose name ends in one of `suffixes` (ASCII case ignored), a file is taken
/// whatever its name, and each output's last extension is replaced by `output_ext` ("a/b.bvh" ->
/// "b.npy"). Collisions are checked on the final names. @throws h3d::Error as plan().
std::vector<Job> plan(const std::vector<std::string>& inputs, const CorpusMapping& mapping,
                      const std::string& prefix, std::vector<std::string>* roots,
                      const std::vector<std::string>& suffixes, const std::string& output_ext);

/// @brief Stable hash of a job's output path (FNV-1a 64): a file's shard never changes when other
/// files are added or the order of inputs changes.
std::uint64_t stable_hash(const std::string& key);

/// @brief Parses "K/N" (0 <= K < N). @throws h3d::Error on a malformed value.
std::pair<int, int> parse_shard(const std::string& spec);

/// @brief Keeps the jobs whose stable_hash(output_rel) % n == k.
std::vector<Job> shard(const std::vector<Job>& jobs, int k, int n);

/// @brief Number of worker threads to use for `requested` (0 = all cores).
int thread_count(int requested);

/// @brief Runs fn(i, worker) for i in [0, n) on `threads` threads with dynamic scheduling. Stops
/// handing out work once `stop` becomes true. Exceptions from fn are not allowed to escape (fn must
/// catch its own); a stray one terminates.
void parallel_for(std::size_t n, int threads, const std::function<void(std::size_t, int)>& fn,
                  const std::atomic<bool>* stop = nullptr);

/// @brief Installs SIGINT/SIGTERM handlers that set the returned flag (a second signal kills).
const std::atomic<bool>& interrupt_flag();

/// @brief Outcome of one job.
struct Result {
  enum class Status { kOk, kFailed, kSkipped, kNotRun };
  std::string input;
  std::string output;  ///< full output path ("" on failure)
  Status status = Status::kNotRun;
  std::string error;                  ///< the reason, when failed
  std::vector<std::string> warnings;  ///< e.g. implausible motion after decoding
  std::size_t frames = 0;             ///< frames written
};

const char* status_name(Result::Status s);

/// @brief A progress display on stderr: a bar with rate and ETA on a terminal; otherwise plain
/// lines (every 10% step at most once a second, every 10 s, and at the end); nothing when quiet.
/// Thread-safe.
class Progress {
 public:
  Progress(std::size_t total, std::string label, bool quiet);
  ~Progress();
  /// @brief Counts one finished job; `frames` feed the rate shown.
  void tick(bool ok, std::size_t frames);
  /// @brief Prints a message line without garbling the bar.
  void message(const std::string& line);
  void finish();

 private:
  void draw(bool force);
  std::mutex mu_;
  std::size_t total_, done_ = 0, failed_ = 0, frames_ = 0;
  std::string label_;
  bool quiet_, tty_, finished_ = false;
  std::chrono::steady_clock::time_point start_, last_draw_;
  std::size_t last_decile_ = 0;
  std::size_t last_printed_ = static_cast<std::size_t>(-1);
};

/// @brief The summary of a batch command, as written by `--summary FILE`.
struct Summary {
  std::string command;  ///< e.g. "convert --to joints"
  std::string shard;    ///< "K/N" or ""
  std::vector<Result> results;
  double seconds = 0;

  std::size_t count(Result::Status s) const;
  std::size_t frames() const;
  /// @brief JSON text (results in job order; deterministic apart from `seconds`).
  std::string to_json() const;
  /// @brief Reads a summary written by to_json(). @throws h3d::Error naming the file.
  static Summary from_json_file(const std::string& path);
  /// @brief Merges shard summaries: results are concatenated and sorted by input; a file present in
  /// two summaries keeps its last successful outcome. @throws h3d::Error when commands differ.
  static Summary merge(const std::vector<Summary>& parts);
};

/// @brief Options every batch command shares.
struct RunOptions {
  std::string output;  ///< output folder
  int threads = 0;     ///< 0 = all cores
  bool quiet = false;  ///< no progress display, failures listed at the end
  bool skip_existing = false;
  bool sync = false;          ///< fsync each output before renaming it into place
  std::string shard;          ///< "K/N" or ""
  std::string summary_path;   ///< write the JSON summary here ("" = none)
  std::string command;        ///< recorded in the summary, e.g. "convert --to joints"
  std::string label = "run";  ///< shown by the progress display
};

/// @brief What one job produces: a float32 array written to OUT/job.output_rel, optional extra
/// files written beside it (OUT/job.output_rel + suffix), and warnings.
struct Output {
  std::vector<std::size_t> shape;
  std::vector<float> data;
  std::vector<std::pair<std::string, std::string>> extras;  ///< (suffix, bytes)
  std::vector<std::string> warnings;
  /// When set, these bytes are the main output instead of the .npy of shape and data (a text
  /// format); shape[0] still gives the frame count.
  std::optional<std::string> bytes;
  std::size_t frames() const { return shape.empty() ? 0 : shape[0]; }
};

/// @brief A job's work: read job.input, fill `out`; throw h3d::Error to fail the job (an error
/// without a file name gets the input's). `worker` indexes per-thread state (0 <= worker <
/// thread_count()).
using WorkFn = std::function<void(const Job& job, int worker, Output& out)>;

/// @brief Runs jobs in parallel with the shared behaviour of the batch commands: sharding, skipping
/// existing outputs, atomic writes (no partial or temporary file is ever left), progress, every
/// failure reported with its reason while the others go on, Ctrl-C finishing the files in flight,
/// and the JSON summary. `after` runs once at the end on shard 0 (e.g. to copy corpus metadata).
/// @throws h3d::Error for a malformed shard.
Summary run(const RunOptions& opt, std::vector<Job> jobs, const WorkFn& work,
            const std::function<void(Progress&)>& after = {});

/// @brief "N ok, M failed, K skipped; F frames in S s" (one line, with its newline).
std::string summary_line(const Summary& s);

/// @brief One "failed: FILE: REASON" line per failure, at most `max_listed`, then a count of the
/// rest.
std::string failure_list(const Summary& s, std::size_t max_listed = 50);

}  // namespace h3d::batch
