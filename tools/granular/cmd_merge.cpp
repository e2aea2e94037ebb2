// granular merge — combine the results of runs of one scene exactly: the raw
// sums of every estimator are added window by window (two halves of a run,
// or replicas with different seeds), and the results are recomputed from the
// merged sums (docs/estimators.md, "Merging").
//
//   granular merge a.h5 b.h5 [c.h5 ...] --out merged.h5
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "commands.hpp"
#include "granular/io/results.hpp"
#include "granular/estimators/estimators.hpp"

namespace granular::cli {

CLI::App* add_merge_command(CLI::App& app, MergeOptions& o) {
  CLI::App* cmd = app.add_subcommand(
      "merge",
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
  // to get results a newer build adds, without re-running).
  if (o.inputs.empty()) throw UsageError("give the results files to merge");
  std::vector<io::ResultsFile> files;
  for (const std::string& path : o.inputs) files.push_back(io::read_results(path));
  io::ResultsFile& base = files.front();
  for (std::size_t f = 1; f < files.size(); ++f) {
    const io::ResultsFile& other = files[f];
    if (estimators::scene_key(other.scene) != estimators::scene_key(base.scene)) {
      throw UsageError(other.path + " is a run of another scene than " + base.path +
                       " (only replicas of one scene, seeds aside, merge)");
    }
    if (other.estimators.size() != base.estimators.size()) {
      throw UsageError(other.path + " holds " + std::to_string(other.estimators.size()) + " estimators, " + base.path +
                       " " + std::to_string(base.estimators.size()));
    }
    for (const auto& mine : base.estimators) {
      const estimators::Estimator* match = nullptr;
      for (const auto& theirs : other.estimators) {
        if (theirs->name() == mine->name()) match = theirs.get();
      }
      if (match == nullptr) throw UsageError(other.path + " has no estimator " + mine->name() + " (" + base.path + " has)");
      try {
        mine->merge(*match);
      } catch (const estimators::MergeError& e) {
        throw UsageError(other.path + ": " + e.what());
      }
    }
  }
  std::map<std::string, std::string> run;
  // One file: the same run, its results recomputed; what it recorded about
  // the run (collisions, times, seed, ...) stays true and is kept.
  if (files.size() == 1) run = base.run;
  run["tool"] = "granular merge";
  std::string from;
  for (const std::string& p : o.inputs) {
    if (!from.empty()) from += ",";
    from += p;
  }
  run["merged_from"] = from;
  std::vector<const estimators::Estimator*> list;
  for (const auto& e : base.estimators) list.push_back(e.get());
  io::write_results(o.out, list, run);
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
