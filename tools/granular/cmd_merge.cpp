// granular merge — combine the results of runs of one scene exactly: the raw
// sums of every estimator are added window by window (two halves of a run,
// or replicas with different seeds), and the results are recomputed from the
// merged sums (docs/estimators.md, "Merging").
//
//   granular merge a.h5 b.h5 [c.h5 ...] --out merged.h5
#include <cstdio>
#include <string>
#include <vector>

#include "commands.hpp"
#include "progress.hpp"
#include "granular/io/results.hpp"
#include "granular/estimators/estimators.hpp"
#include "merging.hpp"

namespace granular::cli {

CLI::App* add_merge_command(CLI::App& app, MergeOptions& o) {
  CLI::App* cmd =
      app.add_subcommand("merge",
                         "Merge results files of runs of the same scene (halves of one run, or replicas) exactly.\n"
                         "Every file must hold the same estimators with the same options (grid, windows, ...).\n"
                         "With one file: rewrites its results from its state with this build's estimators.");
  cmd->add_option("FILES", o.inputs, "Results files (written by granular run --out or granular estimate)")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--out,-o", o.out, "Merged results file to write")->type_name("FILE")->required();
  return cmd;
}

int merge_command(const MergeOptions& o) {
  // One file is allowed: its results are recomputed from its raw sums (e.g.
  // to get results a newer build adds, without re-running). Several: /run
  // keeps the summed counts and times and the list of inputs (merging.hpp).
  Progress progress("granular merge", false);
  progress.start("reading and merging", static_cast<double>(o.inputs.size()), "files");
  Merged merged = merge_results_files(o.inputs, "granular merge",
                                      [&](std::size_t done) { progress.update(static_cast<double>(done)); });
  io::ResultsFile& base = merged.base;
  const std::string from = merged.run["merged_from"];
  record_plugins(merged.run);
  std::vector<const estimators::Estimator*> list;
  for (const auto& e : base.estimators) list.push_back(e.get());
  progress.start("writing " + o.out);
  io::write_results(o.out, list, merged.run);
  progress.clear();
  std::printf("%-27s %s\n", "merged:", from.c_str());
  for (const auto* e : list) {
    const auto& res = e->results();
    std::printf("%-27s %lld windows, observed %.6g\n", (e->name() + ":").c_str(),
                static_cast<long long>(estimators::find_array(res, "windows").i64.at(0)),
                estimators::find_array(res, "observed").f64.at(0));
  }
  std::printf("%-27s %s\n", "results:", o.out.c_str());
  return kExitOk;
}

}  // namespace granular::cli
