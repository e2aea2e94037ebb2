// run_estimators (run.hpp): a scene run for N collisions with estimators.
#include "granular/testing/run.hpp"

#include <stdexcept>

namespace granular::testing {

const estimators::Estimator& RunOutput::estimator(const std::string& name) const {
  if (set) {
    for (std::size_t i = 0; i < set->size(); ++i) {
      if ((*set)[i].name() == name) return (*set)[i];
    }
  }
  throw std::out_of_range("no estimator " + name + " in this run");
}

Measurement RunOutput::get(const std::string& who, const std::string& name, std::size_t index) const {
  return result(estimator(who), name, index);
}

RunOutput run_estimators(const Scene& scene, const RunSpec& spec) {
  if (spec.collisions == 0) throw std::invalid_argument("run_estimators: RunSpec::collisions must be > 0");
  RunOutput out;
  out.set = std::make_unique<estimators::EstimatorSet>();
  for (const std::string& name : estimators::parse_estimator_list(spec.estimators)) {
    out.set->add(estimators::make_estimator(name, scene, spec.options));
  }
  Engine engine(scene);
  const auto check = [](const RunResult& r, const char* part) {
    if (r.reason != StopReason::kCollisions) {
      throw std::runtime_error(std::string("run_estimators: the ") + part + " stopped early: " + r.message);
    }
  };
  if (spec.transient > 0) {
    out.transient = engine.run({.collisions = spec.transient});
    check(out.transient, "transient");
  }
  engine.attach(out.set.get());
  const double dt = spec.sample_interval > 0.0 ? spec.sample_interval : out.set->sample_interval();
  if (dt > 0.0) engine.set_sample_interval(dt);
  out.measured = engine.run({.collisions = spec.collisions});
  check(out.measured, "measured run");
  engine.detach_all();  // the set outlives the engine
  return out;
}

}  // namespace granular::testing
