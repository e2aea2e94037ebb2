// The error-bar calibration of Calibration.ReplicaSpreadMatchesReportedErrors
// (tests/estimator_planning_test.cpp; docs/validation.md, "Error bars and the
// planner") at any number of replicas, under either impulse rule, with each
// replica's own grain set (the test's) or one grain set shared by all.
//
// The small chute (W = 20, 300 grains, the W = 50 scene's physics otherwise),
// a transient of 3e5 collisions, then `collisions` collisions measured by
// profiles and stress in one bulk cell (x in [-5, 5], y in [15, 40], windows
// of 0.25). For each quantity: every replica's z against the weighted pooled
// mean with its own error, and sum z^2 against chi^2 with replicas - 1 dof.
//
//   build/bench/granular_calibration_study REPLICAS RULE SHARED [SEED0 [COLLISIONS]]
//     RULE    unit_normal | unbiased  (collisions.impulse_rule)
//     SHARED  0: replica r draws everything from seed SEED0 + r (the test);
//             S > 0: every replica starts from seed S's grains (diameters and
//             lattice positions) with its own Maxwellian velocities (T = 1,
//             std::mt19937_64 seeded 1000 + r) and its own injection draws
//             (seed SEED0 + r), so replicas differ only in their dynamics.
//     SEED0   default 100; COLLISIONS default 1e6 (the test's).
#include <gsl/gsl_cdf.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "granular/engine.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/scene.hpp"

namespace {

using namespace granular;
using namespace granular::estimators;

// The calibration test's scene (tests/estimator_planning_test.cpp): the
// shipped small chute, one seed per replica.
Scene small_chute(std::uint64_t seed, ImpulseRule rule) {
  Scene s = load_scene(GRANULAR_SOURCE_DIR "/data/scenes/small-chute-w20.toml");
  s.seed = seed;
  s.impulse_rule = rule;
  validate(s);
  return s;
}

struct Value {
  double v, err, tau;
  bool converged;
};

Value get(const std::vector<NamedArray>& r, const std::string& name, std::size_t i) {
  return {find_array(r, name).f64.at(i), find_array(r, name + "_err").f64.at(i), find_array(r, name + "_tau").f64.at(i),
          find_array(r, name + "_converged").i64.at(i) != 0};
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: %s REPLICAS unit_normal|unbiased SHARED [SEED0 [COLLISIONS]]\n", argv[0]);
    return 2;
  }
  const int replicas = std::atoi(argv[1]);
  const std::string rule_name = argv[2];
  if (replicas < 2 || (rule_name != "unit_normal" && rule_name != "unbiased")) {
    std::fprintf(stderr, "%s: REPLICAS must be >= 2 and RULE unit_normal or unbiased\n", argv[0]);
    return 2;
  }
  const ImpulseRule rule = rule_name == "unbiased" ? ImpulseRule::kUnbiased : ImpulseRule::kUnitNormal;
  const std::uint64_t shared_seed = std::strtoull(argv[3], nullptr, 10);
  const std::uint64_t seed0 = argc > 4 ? std::strtoull(argv[4], nullptr, 10) : 100;
  const std::uint64_t measured = argc > 5 ? static_cast<std::uint64_t>(std::atof(argv[5])) : 1'000'000;
  const Options bulk{{"region", "-5,5,15,40"}, {"cells", "1,1"}, {"window", "0.25"}};
  const char* const names[3] = {"packing fraction", "v_y", "sigma_yy"};

  std::vector<GrainState> shared;
  if (shared_seed > 0) {
    const Snapshot s0 = Engine(small_chute(shared_seed, rule)).snapshot();
    for (std::size_t i = 0; i < s0.r.size(); ++i) shared.push_back({s0.r[i], s0.v[i], 2.0 * s0.radius[i]});
  }
  std::vector<std::vector<Value>> runs;
  for (int r = 0; r < replicas; ++r) {
    const Scene scene = small_chute(seed0 + static_cast<std::uint64_t>(r), rule);
    std::vector<GrainState> g = shared;
    std::mt19937_64 gen(1000 + static_cast<std::uint64_t>(r));
    std::normal_distribution<double> normal(0.0, 1.0);
    for (GrainState& q : g) q.v = {normal(gen), normal(gen)};
    Engine engine = shared.empty() ? Engine(scene) : Engine(scene, g);
    engine.run({.collisions = 300'000});
    EstimatorSet set;
    Estimator& profiles = set.add(make_estimator("profiles", scene, bulk));
    Estimator& stress = set.add(make_estimator("stress", scene, bulk));
    engine.attach(&set);
    const RunResult res = engine.run({.collisions = measured});
    if (res.reason != StopReason::kCollisions) {
      std::fprintf(stderr, "replica %d stopped early: %s\n", r, res.message.c_str());
      return 1;
    }
    runs.push_back({get(profiles.results(), "packing_fraction", 0), get(profiles.results(), "velocity", 1),
                    get(stress.results(), "sigma", 2)});
    std::printf("replica %2d (seed %llu):", r, static_cast<unsigned long long>(seed0 + r));
    for (const Value& v : runs.back())
      std::printf("  %.6g +- %.3g (tau %.3g%s)", v.v, v.err, v.tau, v.converged ? "" : ", not converged");
    std::printf("\n");
    std::fflush(stdout);
  }
  const double df = replicas - 1;
  for (int q = 0; q < 3; ++q) {
    double sw = 0, swx = 0;
    for (const auto& run : runs) {
      const double w = 1.0 / (run[q].err * run[q].err);
      sw += w;
      swx += w * run[q].v;
    }
    const double mean = swx / sw;
    double chi2 = 0, zmax = 0;
    for (const auto& run : runs) {
      const double z = (run[q].v - mean) / run[q].err;
      chi2 += z * z;
      zmax = std::max(zmax, std::abs(z));
    }
    std::printf("%-16s pooled %.6g +- %.3g  chi2 = %.2f for %g dof, p(chi2 >) = %.3f, max |z| %.2f\n", names[q], mean,
                1.0 / std::sqrt(sw), chi2, df, gsl_cdf_chisq_Q(chi2, df), zmax);
  }
  return 0;
}
