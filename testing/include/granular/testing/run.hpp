// granular testing — run a scene for a number of collisions with estimators
// attached and return their results (the engine and estimators as the
// `granular run --estimators` command uses them).
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "granular/engine.hpp"
#include "granular/estimators/estimator.hpp"
#include "granular/scene.hpp"
#include "granular/testing/statistics.hpp"

namespace granular::testing {

struct RunSpec {
  std::uint64_t transient = 0;       // pair collisions run before the estimators are attached
  std::uint64_t collisions = 0;      // pair collisions measured (> 0)
  std::string estimators = {};       // "energy,profiles" (registered names, plug-ins included)
  estimators::Options options = {};  // KEY -> VALUE, or NAME.KEY -> VALUE for one (as --set)
  double sample_interval = 0.0;      // [time]; 0: the estimators' own (EstimatorSet::sample_interval)
};

struct RunOutput {
  RunResult transient = {}, measured = {};  // the engine's reports (reason kCollisions when all went well)
  std::unique_ptr<estimators::EstimatorSet> set;
  // The named estimator (throws std::out_of_range when absent).
  const estimators::Estimator& estimator(const std::string& name) const;
  // result(estimator(who), name, index).
  Measurement get(const std::string& who, const std::string& name, std::size_t index = 0) const;
};

// Builds the engine for `scene`, runs the transient, attaches the estimators,
// runs the measured collisions and returns. Throws estimators::ConfigError for
// bad names or options and std::runtime_error when a run stops early (its
// reason and message).
RunOutput run_estimators(const Scene& scene, const RunSpec& spec);

}  // namespace granular::testing
