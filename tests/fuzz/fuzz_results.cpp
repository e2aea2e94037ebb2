// libFuzzer target: a results file -> read_results (the stored scene, the
// estimators rebuilt from their options, their state loaded) and every
// estimator's results recomputed from that state, as `granular merge` does.
// Inputs: edit scripts on small results files (h5_mutate.hpp).
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz_common.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/io/results.hpp"

namespace {
const std::string kPath = granular::fuzz::input_path("results.h5");
}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  granular::fuzz::quiet_hdf5();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (!granular::fuzz::prepare_file(kPath, data, size)) return 0;
  granular::fuzz::refusals_only([&] {
    granular::io::ResultsFile file = granular::io::read_results(kPath);
    for (const auto& e : file.estimators) (void)e->results();
  });
  return 0;
}
