// granular estimators — results files (HDF5), the one place estimators' named
// arrays meet a file. Layout (docs/format.md, "Results files"):
//
//   /                           attrs: format = "granular-results", format_version, creator
//   /scene                      attrs: every Scene field, and the TOML text
//   /run                        attrs: what the tool recorded about the run (strings)
//   /estimators/<name>          attrs: name, description, options (JSON object), and one
//                               attribute per option key
//   /estimators/<name>/state/   the raw sums (Estimator::state()), one dataset each
//   /estimators/<name>/results/ the results with error bars (Estimator::results())
//
// Every dataset has attributes `unit` and `description`. Files are written to
// PATH.tmp and renamed. Everything is readable with plain h5py.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "granular/estimators/estimator.hpp"
#include "granular/estimators/named_array.hpp"
#include "granular/scene.hpp"

namespace granular::estimators {

// Errors reading or writing a results file: "FILE: OBJECT: what is wrong".
class ResultsFileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct ResultsFile {
  std::string path;
  std::string creator;                     // "granular 0.1.0"
  Scene scene;                             // as stored (seed included)
  std::map<std::string, std::string> run;  // /run attributes
  // Rebuilt from the registry with the stored options, state loaded; their
  // results are recomputed from the state (and equal the stored ones).
  std::vector<std::unique_ptr<Estimator>> estimators;
};

// A group of named arrays written beside /estimators, e.g. an ensemble's
// between-replica spread ("/ensemble/stress"); string attributes on it.
struct ExtraGroup {
  std::string path;  // absolute, "/a/b"
  std::map<std::string, std::string> attributes;
  std::vector<NamedArray> arrays;
};

// Writes every estimator's state and results (all built for one scene), and
// the extra groups after them.
void write_results(const std::string& path, const std::vector<const Estimator*>& estimators,
                   const std::map<std::string, std::string>& run = {}, const std::vector<ExtraGroup>& extra = {});
ResultsFile read_results(const std::string& path);

// The named arrays of one group, e.g. "/estimators/stress/results".
std::vector<NamedArray> read_arrays(const std::string& path, const std::string& group);

}  // namespace granular::estimators
