// h3d corpus check: a read-only consistency report of a HumanML3D tree.

#include <cstdio>
#include <memory>

#include "cli/commands.hpp"
#include "formats/batch.hpp"
#include "formats/corpus.hpp"
#include "formats/error.hpp"
#include "formats/files.hpp"

namespace h3d::cli {

namespace {
struct CorpusArgs {
  std::string root, json;
  int jobs = 0;
  std::size_t max_listed = 200;
};
struct MergeArgs {
  std::vector<std::string> parts;
  std::string output;
};
}  // namespace

void add_corpus(CLI::App& app, Registry& reg) {
  CLI::App* corpus = app.add_subcommand("corpus", "Work with HumanML3D corpus trees");
  corpus->require_subcommand(1);
  auto a = std::make_shared<CorpusArgs>();
  CLI::App* c = corpus->add_subcommand(
      "check",
      "Report what is wrong in a HumanML3D tree without changing it: missing feature/joint/text "
      "pairs,\n"
      "damaged, empty or NaN clips, bad shapes, frame counts that disagree, ids in splits without "
      "files,\n"
      "malformed captions, a bad Mean/Std pair. Exit 0 when no errors, 1 when any.");
  c->add_option("root", a->root, "The HumanML3D root folder")->required();
  c->add_option("--json", a->json, "Also write the findings as JSON to this file");
  c->add_option("-j,--jobs", a->jobs, "Worker threads (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--max-listed", a->max_listed, "List at most this many findings (default 200)");
  reg.push_back({c, [a]() -> int {
                   if (!files::is_directory(a->root)) {
                     std::fprintf(stderr, "h3d corpus check: error: %s is not a folder\n",
                                  a->root.c_str());
                     return 2;
                   }
                   const corpus::CheckReport rep = corpus::check(a->root, a->jobs);
                   std::fputs(rep.to_text(a->max_listed).c_str(), stdout);
                   if (!a->json.empty()) files::write_atomic(a->json, rep.to_json());
                   return rep.errors() ? 1 : 0;
                 }});

  auto m = std::make_shared<MergeArgs>();
  CLI::App* mc = app.add_subcommand(
      "merge-summaries",
      "Merge the JSON summaries of shards (--shard K/N) of one batch command into one summary.");
  mc->add_option("summaries", m->parts, "Summary files")->required();
  mc->add_option("-o,--output", m->output, "Merged summary file")->required();
  reg.push_back({mc, [m]() -> int {
                   std::vector<batch::Summary> parts;
                   for (const auto& p : m->parts)
                     parts.push_back(batch::Summary::from_json_file(p));
                   batch::Summary s = batch::Summary::merge(parts);
                   files::write_atomic(m->output, s.to_json());
                   std::fputs(batch::summary_line(s).c_str(), stdout);
                   return s.count(batch::Result::Status::kFailed) ? 1 : 0;
                 }});
}

}  // namespace h3d::cli
