// The planner and the honesty of the error bars, on a small chute (W = 20,
// 300 grains; the W = 50 chute's physics otherwise: mu = 0.9, p = 0.5, TC).
//
//  - Planner: the error a short run predicts for a run 4x as long,
//    err sqrt(T / 4T) (planning.hpp), against the error that run reports.
//  - Calibration: independent replicas (own seed, own transient) of the chute;
//    the spread of their values about the pooled mean against the error each
//    replica reports: sum z^2 is chi^2 with n - 1 degrees of freedom if the
//    error bars are right. The reference is the pooled mean of the replicas
//    themselves (no external value exists for this small chute), so the test
//    checks the errors, not the values.
//
// Bulk quantities: one grid cell covering the region x in [-5, 5] (5 from the
// walls, the estimators' kBulkMargin), y in [15, 40] (inside the dense column,
// away from the sieve and from the column's top), so packing fraction, v_y
// and sigma_yy are single numbers with error bars.
#include <gtest/gtest.h>
#include <gsl/gsl_cdf.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "granular/engine.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/estimators/planning.hpp"
#include "granular/scene.hpp"

namespace {

using namespace granular;
using namespace granular::estimators;

// The shipped small chute (W = 20, 300 grains; the W = 50 chute's values
// otherwise), one seed per replica.
Scene small_chute(std::uint64_t seed) {
  Scene s = load_scene(GRANULAR_SOURCE_DIR "/data/scenes/small-chute-w20.toml");
  s.seed = seed;
  validate(s);
  return s;
}

// 1000 collisions per grain, ~150 time units: the flow (v_y ~ -5.4) passes
// the 90-high column about 9 times, and the initial lattice is long gone.
constexpr std::uint64_t kTransient = 300'000;

const Options kBulk{{"region", "-5,5,15,40"}, {"cells", "1,1"}, {"window", "0.25"}};

struct Bulk {
  double value[3], error[3];
  bool converged[3];
  double tau[3];
  std::int64_t windows;
};
const char* const kNames[3] = {"packing fraction", "v_y", "sigma_yy"};

Bulk read_bulk(const Estimator& profiles, const Estimator& stress) {
  Bulk b{};
  const auto& p = profiles.results();
  const auto& s = stress.results();
  const auto get = [](const std::vector<NamedArray>& r, const char* name, std::size_t i, double& v, double& e, bool& c,
                      double& t) {
    const std::string n(name);
    v = find_array(r, n).f64.at(i);
    e = find_array(r, n + "_err").f64.at(i);
    c = find_array(r, n + "_converged").i64.at(i) != 0;
    t = find_array(r, n + "_tau").f64.at(i);
  };
  get(p, "packing_fraction", 0, b.value[0], b.error[0], b.converged[0], b.tau[0]);
  get(p, "velocity", 1, b.value[1], b.error[1], b.converged[1], b.tau[1]);
  get(s, "sigma", 2, b.value[2], b.error[2], b.converged[2], b.tau[2]);
  b.windows = find_array(p, "windows").i64.at(0);
  return b;
}

TEST(Planning, Targets) {
  const ErrorTarget a = parse_error_target("0.002");
  EXPECT_FALSE(a.relative);
  EXPECT_DOUBLE_EQ(a.absolute(-7.0), 0.002);
  const ErrorTarget r = parse_error_target("5%");
  EXPECT_TRUE(r.relative);
  EXPECT_DOUBLE_EQ(r.absolute(-2.0), 0.1);
  for (const char* bad : {"", "%", "0", "-1", "abc", "5%%", "1e999", "nan"}) {
    EXPECT_THROW(parse_error_target(bad), std::invalid_argument) << bad;
  }
  // T_needed = T (err / target)^2; not converged: at least kConvergeTaus tau.
  EXPECT_DOUBLE_EQ(plan_factor(0.2, 1.0, true, 100.0, 0.1), 4.0);
  EXPECT_DOUBLE_EQ(plan_factor(0.2, 50.0, false, 100.0, 0.1), kConvergeTaus * 50.0 / 100.0);
  EXPECT_DOUBLE_EQ(predicted_error(0.2, 10.0, 40.0), 0.1);
  const RunCost c = run_cost({{"time_start", "10"}, {"time_end", "30"}, {"collisions", "1000"}});
  EXPECT_DOUBLE_EQ(c.simulated_time, 20.0);
  EXPECT_DOUBLE_EQ(c.collisions, 1000.0);
  EXPECT_TRUE(std::isnan(c.cpu_seconds));  // unknown, not zero
}

TEST(Planning, ArrayWorstElementAndCosts) {
  // Three elements: one meets 0.1, one needs 4x, one is undefined; one more
  // is within its error of 0 (left out of a relative target).
  std::vector<NamedArray> r;
  r.push_back(make_array("x", {4}, {1.0, 2.0, NAN, 0.01}, "u", "", true));
  r.push_back(make_array("x_err", {4}, {0.05, 0.2, NAN, 0.05}, "u", ""));
  r.push_back(make_array("x_tau", {4}, {1.0, 1.0, NAN, 1.0}, "time", ""));
  r.push_back(make_int_array("x_converged", {4}, {1, 1, 0, 1}, "", ""));
  r.push_back(make_scalar("observed", 100.0, "time", ""));
  r.push_back(make_int_array("windows", {}, {400}, "", ""));
  RunCost cost;
  cost.simulated_time = 100.0, cost.collisions = 1e6, cost.cpu_seconds = 2.0;
  const ResultPlan p = plan_result("e.x", r, "x", cost, parse_error_target("5%"));
  EXPECT_EQ(p.elements, 2u);
  EXPECT_EQ(p.undefined, 1u);
  EXPECT_EQ(p.near_zero, 1u);
  EXPECT_EQ(p.missing, 1u);
  EXPECT_EQ(p.worst, 1u);
  EXPECT_DOUBLE_EQ(p.factor, 4.0);  // 0.2 / (5% of 2) = 2, squared
  EXPECT_DOUBLE_EQ(p.time_needed, 400.0);
  EXPECT_DOUBLE_EQ(p.collisions_needed, 4e6);
  EXPECT_DOUBLE_EQ(p.cpu_seconds_needed, 8.0);
  EXPECT_TRUE(p.reliable);
  EXPECT_EQ(statistical_results(r), std::vector<std::string>{"x"});
  EXPECT_THROW(plan_result("e.y", r, "y", cost, parse_error_target("1")), std::out_of_range);
}

// The planner's validation: on the small chute, a short run (T, >= 100
// windows) predicts the error of a run 4T long as err sqrt(1/4); the 4T run
// (the same trajectory continued, measured from the same start) reports its
// own error. They must agree within 30% for every bulk quantity whose errors
// converged in both runs. The 30% is the precision of a blocking error itself
// (~1/sqrt(2 n_blocks) with tens of blocks, for each of the two errors).
TEST(Planning, ShortRunPredictsTheErrorOfALongerRun) {
  const Scene scene = small_chute(7);
  Engine engine(scene);
  engine.run({.collisions = kTransient});
  EstimatorSet set;
  Estimator& profiles = set.add(make_estimator("profiles", scene, kBulk));
  Estimator& stress = set.add(make_estimator("stress", scene, kBulk));
  engine.attach(&set);
  const double t0 = engine.time();
  constexpr std::uint64_t kShort = 800'000;
  ASSERT_EQ(engine.run({.collisions = kShort}).reason, StopReason::kCollisions);
  const double t_short = engine.time() - t0;
  const Bulk a = read_bulk(profiles, stress);
  // Run on until 4x the simulated time.
  ASSERT_EQ(engine.run({.duration = 3.0 * t_short}).reason, StopReason::kTime);
  const double t_long = engine.time() - t0;
  const Bulk b = read_bulk(profiles, stress);
  std::printf("short run %.4g time units (%lld windows), long run %.4g (%lld windows)\n", t_short,
              static_cast<long long>(a.windows), t_long, static_cast<long long>(b.windows));
  ASSERT_GE(a.windows, 100);
  int checked = 0;
  for (int q = 0; q < 3; ++q) {
    const double predicted = predicted_error(a.error[q], t_short, t_long);
    const double ratio = b.error[q] / predicted;
    std::printf(
        "%-17s short %.5g +- %.3g (tau %.3g, conv %d)  long %.5g +- %.3g (conv %d)  predicted %.3g  "
        "measured/predicted %.3f\n",
        kNames[q], a.value[q], a.error[q], a.tau[q], a.converged[q], b.value[q], b.error[q], b.converged[q], predicted,
        ratio);
    ASSERT_TRUE(a.converged[q] && b.converged[q]) << kNames[q] << ": choose windows so that both errors converge";
    EXPECT_NEAR(ratio, 1.0, 0.30) << kNames[q];
    ++checked;
  }
  EXPECT_EQ(checked, 3);
}

// Error calibration: kReplicas independent runs; for each quantity the z of
// every replica against the weighted pooled mean with its own error, and
// sum z^2 tested two-sided against chi^2 with kReplicas - 1 degrees of
// freedom at significance 1% (for each of the three quantities): too large a
// sum means the errors are too small, too small a sum that they are too large.
// Each replica measures 1e6 collisions (~500 time units, 2000 windows): with
// 4e5 (~200 time units) the errors of the packing fraction and v_y were too
// small (chi2 = 27.5 and 33.9 for 9 dof), a slow tail of the correlation
// that 800 windows do not resolve (docs/validation.md).
TEST(Calibration, ReplicaSpreadMatchesReportedErrors) {
  constexpr int kReplicas = 8;
  constexpr std::uint64_t kMeasured = 1'000'000;
  std::vector<Bulk> runs;
  for (int r = 0; r < kReplicas; ++r) {
    const Scene scene = small_chute(100 + static_cast<std::uint64_t>(r));
    Engine engine(scene);
    engine.run({.collisions = kTransient});
    EstimatorSet set;
    Estimator& profiles = set.add(make_estimator("profiles", scene, kBulk));
    Estimator& stress = set.add(make_estimator("stress", scene, kBulk));
    engine.attach(&set);
    ASSERT_EQ(engine.run({.collisions = kMeasured}).reason, StopReason::kCollisions);
    runs.push_back(read_bulk(profiles, stress));
  }
  const double df = kReplicas - 1;
  const double alpha = 0.01;
  const double lo = gsl_cdf_chisq_Pinv(0.5 * alpha, df), hi = gsl_cdf_chisq_Qinv(0.5 * alpha, df);
  for (int q = 0; q < 3; ++q) {
    double sw = 0, swx = 0;
    for (const Bulk& b : runs) {
      ASSERT_TRUE(b.converged[q] && b.error[q] > 0) << kNames[q] << ": an error did not converge";
      const double w = 1.0 / (b.error[q] * b.error[q]);
      sw += w;
      swx += w * b.value[q];
    }
    const double mean = swx / sw;
    double chi2 = 0, zmax = 0;
    std::printf("%-17s pooled %.6g +- %.3g; z:", kNames[q], mean, 1.0 / std::sqrt(sw));
    for (const Bulk& b : runs) {
      const double z = (b.value[q] - mean) / b.error[q];
      chi2 += z * z;
      zmax = std::max(zmax, std::abs(z));
      std::printf(" %+.2f", z);
    }
    std::printf(
        "\n%-17s chi2 = %.2f for %g dof (%.0f%% interval [%.2f, %.2f]), p = %.3f, max |z| %.2f, "
        "windows %lld\n",
        "", chi2, df, 100 * (1 - alpha), lo, hi, gsl_cdf_chisq_Q(chi2, df), zmax,
        static_cast<long long>(runs[0].windows));
    EXPECT_GT(chi2, lo) << kNames[q] << ": errors too large for the replicas' spread";
    EXPECT_LT(chi2, hi) << kNames[q] << ": errors too small for the replicas' spread";
  }
}

}  // namespace
