#pragma once
/// @file
/// @brief Mapping-quality reports: one self-contained HTML page per clip (its figures as PNG files
/// beside it, its metrics as JSON) and a corpus page (index.html, a sortable table of every clip,
/// worst first, linking to their pages; failed clips with their errors) with metrics.json. Pages
/// use no external resource and no network: they open offline from the file system.
///
/// Layout under the report folder DIR:
///   DIR/index.html                      the corpus page
///   DIR/metrics.json                    corpus totals and every clip's summary or error
///   DIR/clips/NAME/index.html           a clip's page (failed clips too: their error)
///   DIR/clips/NAME/metrics.json         the clip's summary and per-frame series
///   DIR/clips/NAME/*.png, animation.gif its figures
/// NAME is the clip's name with every character outside [A-Za-z0-9._-] replaced by '_'.
///
/// Two ways to use it: report_clip() per clip (thread-safe; e.g. one per worker) then
/// write_corpus_report() once; or render_clip_report() to get the files in memory and write them
/// yourself (as `h3d report` does through batch::run).

#include <cstddef>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "validate/metrics.hpp"

namespace h3d::validate {

/// @brief Options of the pages.
struct ReportOptions {
  std::string title = "h3dkit mapping report";
  bool figures = true;  ///< write the PNG figures
  /// Frames of the stick figures; empty: first, worst, middle, last (default_stick_frames()).
  /// Frames beyond the clip are dropped.
  std::vector<std::size_t> stick_frames;
  bool animation = false;                  ///< also an animated GIF of the stick figures
  std::size_t animation_max_frames = 200;  ///< GIF frames at most (every k-th frame beyond)
  bool per_frame_json = true;              ///< per-frame series in the clip's metrics.json
  /// @brief Extra columns of the corpus page's clip table, after the report's own (e.g. h3d
  /// pipeline --sim's playback figures): their headers, and per clip name its cells (text;
  /// cells that read as numbers sort as numbers; a clip without cells gets empty ones).
  std::vector<std::string> extra_headers;
  std::map<std::string, std::vector<std::string>> extra_cells;
  std::string extra_note;  ///< HTML above the clip table (e.g. where the extra columns come from)
};

/// @brief A clip's report files in memory, paths relative to the report root.
struct ClipReportFiles {
  std::string page;  ///< the page's path, "clips/NAME/index.html"
  std::vector<std::pair<std::string, std::string>> files;  ///< (path, bytes), the page last
  /// The clip's summary as JSON text (summary_json()), made with its metrics.json from one
  /// serialisation, for ok_entry() (the corpus's metrics.json); "" for failed clips' pages.
  std::string summary_text;
};

/// @brief "clips/NAME/index.html" for a clip name (see the file comment).
std::string clip_page_path(const std::string& name);

/// @brief The page, its figures and its metrics.json, in memory.
/// @param model the robot the metrics were computed with (nullptr: RobotModel::nao()).
/// @throws h3d::Error when a figure cannot be drawn.
ClipReportFiles render_clip_report(const ClipInput& clip, const ClipMetrics& metrics,
                                   const ReportOptions& options,
                                   const mapper::RobotModel* model = nullptr);

/// @brief The page of a clip that could not be measured (its error), in memory.
ClipReportFiles render_failed_clip_page(const ClipEntry& entry, const ReportOptions& options);

/// @brief Writes files under `dir` atomically (each: temporary file + rename; folders created).
/// @throws h3d::Error naming the file.
void write_files(const std::string& dir, const ClipReportFiles& files, bool sync = false);

/// @brief Measures one clip and writes its page under `dir`. Never throws for a bad clip: its
/// error (bad sizes, NaN, a spec that cannot be computed, a file that cannot be written) is in
/// the returned entry, which write_corpus_report() then lists. Thread-safe.
ClipEntry report_clip(const std::string& dir, const ClipInput& clip,
                      const MetricsOptions& metrics_options = {},
                      const ReportOptions& report_options = {});

/// @brief The summary entry of a measured clip whose page is at `page`. @param summary_text its
/// summary's text when already made (ClipReportFiles::summary_text); "": made here.
ClipEntry ok_entry(const ClipMetrics& metrics, const std::string& page,
                   std::string summary_text = {});

/// @brief The corpus page (index.html) for entries, in memory: totals, and a table of every clip
/// (worst first; failed clips first, with their errors) sortable by any column, linking to the
/// clip pages.
std::string render_corpus_page(const std::vector<ClipEntry>& entries, const CorpusMetrics& totals,
                               const ReportOptions& options);

/// @brief Writes DIR/index.html and DIR/metrics.json, and the page of every failed entry that has
/// none (setting its `page`). @return the totals.
/// @throws h3d::Error when a file cannot be written or two entries have the same page.
CorpusMetrics write_corpus_report(const std::string& dir, std::vector<ClipEntry>& entries,
                                  const ReportOptions& options = {}, bool sync = false);

/// @brief report_clip() of every clip (in order, one thread), then write_corpus_report() with
/// them and the failures given (clips that failed before they could be measured).
CorpusMetrics write_report(const std::string& dir, const std::vector<ClipInput>& clips,
                           const std::vector<ClipEntry>& failures = {},
                           const MetricsOptions& metrics_options = {},
                           const ReportOptions& report_options = {});

/// @brief Escapes text for HTML (& < > " ').
std::string html_escape(const std::string& s);

/// @brief The report's page head (doctype, title, the report's style sheet, `<body>`) and tail
/// (the table-sorting script for `class="sortable"` tables, `</body></html>`), for other pages in
/// the report's style (h3d sim eval's).
std::string report_page_head(const std::string& title);
std::string report_page_tail();

}  // namespace h3d::validate
