// granular::io — results files (HDF5), where estimators' named arrays meet a
// file; the estimators themselves know nothing of HDF5. Layout (docs/format.md, "Results files"):
//
//   /                           attrs: format = "granular-results", format_version, creator
//   /h5md                       H5MD 1.1's version, author, creator (as a stream's)
//   /scene                      attrs: every Scene field, and the TOML text
//   /run                        attrs: what the tool recorded about the run, each stored
//                               with the type its text has (number, list, boolean, string)
//   /estimators/<name>          attrs: name, description, options (JSON object), and one
//                               attribute per option key (typed the same way)
//   /estimators/<name>/state/   the raw sums (Estimator::state()), one dataset each
//   /estimators/<name>/results/ the results with error bars (Estimator::results())
//
// Every dataset has attributes `unit` and `description`, and `dims` and
// `components` where the array names its axes (NamedArray::dims, components).
// `run` and the options are text in C++ either way: files of format 1.x,
// which stored them as strings, read the same. Files are written to
// PATH.tmp and renamed. Everything is readable with plain h5py. Readers check
// every dataset's type and size before allocating, the options' consistency,
// and (Estimator::load_state) each state array against the estimator's own
// layout; every refusal names the file and the dataset.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "granular/estimators/estimator.hpp"
#include "granular/estimators/named_array.hpp"
#include "granular/scene.hpp"

namespace granular::io {

using estimators::Estimator;
using estimators::NamedArray;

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
// The same reader on a file's bytes in memory; `name` prefixes the messages.
ResultsFile read_results_image(std::string_view bytes, const std::string& name);

// A results file's format tag and version checked and its estimator groups
// listed, without reading their data (what `granular fit` probes first).
struct ResultsSummary {
  std::uint64_t format_major = 0, format_minor = 0;
  std::vector<std::string> estimators;  // the groups under /estimators
};
ResultsSummary probe_results(const std::string& path);
// Whether the file has the group (e.g. "/estimators/energy/results").
bool has_group(const std::string& path, const std::string& group);

// The named arrays of one group, e.g. "/estimators/stress/results".
std::vector<NamedArray> read_arrays(const std::string& path, const std::string& group);

}  // namespace granular::io
