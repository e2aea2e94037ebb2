// granular command — merging results files of runs of one scene (halves of a
// run, replicas, the replicas of an ensemble) and the between-replica spread.
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "granular/estimators/estimators.hpp"
#include "granular/io/results.hpp"

namespace granular::cli {

// The inputs merged exactly, in the order given (the merged sums, and so the
// results, depend only on that order: an ensemble merges its replicas in
// replica order however they were run). `run` is the merged file's /run:
//   inputs           number of files merged
//   merged_from      their paths, comma-separated
//   seeds            the seed of each input, comma-separated, in input order
//   scene_sets       each input's scene_set ("" where none), ';'-separated
//   collisions, transient_collisions, events
//                    summed over the inputs
//   simulated_time, cpu_seconds
//                    summed over the inputs
//   stop_reason      the inputs' common stop reason, or "mixed: a,b,..."
//   scene, estimators  the first input's
// With one input its /run is kept as it was (the same run, recomputed), with
// `inputs` = 1 and `merged_from` added. `tool` is set in every case.
struct Merged {
  io::ResultsFile base;  // the first file, every estimator merged
  std::map<std::string, std::string> run;
};
// Throws UsageError naming the file that does not merge (another scene,
// another set of estimators or options).
// `progress`, when given, is called with the number of files read and merged so far.
Merged merge_results_files(const std::vector<std::string>& paths, const std::string& tool,
                           const std::function<void(std::size_t)>& progress = {});

// Between-replica spread of every statistical result of every estimator: for
// each result X with an error X_err, per element, over the R >= 2 replicas
//   X_replica_mean = (1/R) sum_r X_r
//   X_replica_err  = sqrt( sum_r (X_r - X_replica_mean)^2 / (R - 1) ) / sqrt(R)
// (the standard error of the replicas' mean: an error estimate independent of
// the block averaging). `spread` maps an estimator's name to those arrays.
struct Spread {
  std::map<std::string, std::vector<estimators::NamedArray>> arrays;
  // Per estimator and result X: the median over X's finite elements of
  // X_replica_err / X_err (X_err of the merged file): about 1 when the two
  // error estimates agree. Key "estimator/X".
  std::map<std::string, double> median_ratio;
  std::map<std::string, std::size_t> elements;  // how many elements entered each median
};
Spread replica_spread(const std::vector<io::ResultsFile>& replicas, const io::ResultsFile& merged);

}  // namespace granular::cli
