// The paper's chute (Denniston & Li 1999): W = 50, 3100 grains, mu = 0.9,
// sieve floor with reflection probability p = 0.5, escaped grains re-injected
// at the top. One run of the shipped scene checks
//   - the sieve: the fraction of floor hits reflected is p within binomial
//     error (each hit is an independent Bernoulli(p) draw);
//   - injection: every injected grain lies in the injection band and overlaps
//     no other grain at the moment it appears;
//   - steady flow without collapse: after a transient, the mass in the column
//     and the mean flow velocity are stationary (first half = second half of
//     the measurement within 3 combined standard errors), and every run()
//     returns kCollisions (not kCollapse; an injection failure would throw).
// docs/validation-engine.md gives the measured numbers.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <string>
#include <vector>

#include "granular/granular.hpp"
#include "granular/testing.hpp"

namespace {

using namespace granular;
namespace gt = granular::testing;  // the validation-test helpers (docs/testing.md)

constexpr double kYColumn = 180.0;  // [length] "the column": grains below this height

class ChuteWatch : public Observer {
 public:
  explicit ChuteWatch(const Engine& e) : engine_(e) {}
  std::uint32_t wants() const override { return kSieveEvents | kInjectionEvents | kSampleEvents; }

  void on_sieve(const SieveEvent& v) override {
    ++hits;
    if (v.outcome == SieveOutcome::kReflected) ++reflected;
  }

  // The observer holds the engine (const) and may read a snapshot here: it is
  // the state at the injection time, with the new grain already in place.
  void on_injection(const Injection& in) override {
    ++injections;
    const Scene& s = engine_.scene();
    const Snapshot st = engine_.snapshot();
    if (!(st.r[in.id] == in.r) || st.radius[in.id] != in.radius || !(in.v == s.inject_velocity)) ++misplaced;
    const double half = 0.5 * s.width;
    if (in.r.x < -half + in.radius || in.r.x > half - in.radius || in.r.y < s.inject_height ||
        in.r.y > s.height - in.radius) {
      ++misplaced;
    }
    for (std::size_t j = 0; j < st.r.size(); ++j) {
      if (j == in.id) continue;
      const double ratio = norm(st.r[j] - in.r) / (st.radius[j] + in.radius);
      min_ratio = std::min(min_ratio, ratio);
    }
  }

  // One value of each series per sample (every 0.1 time units).
  void on_sample(const Sample& st) override {
    if (!measuring) return;
    double n = 0, vy = 0;
    for (std::size_t i = 0; i < st.r.size(); ++i) {
      if (st.r[i].y < kYColumn) {
        n += 1;
        vy += st.v[i].y;
      }
    }
    mass.push_back(n);
    flow.push_back(vy / n);
  }

  bool measuring = false;
  std::uint64_t hits = 0, reflected = 0, injections = 0, misplaced = 0;
  double min_ratio = std::numeric_limits<double>::infinity();
  std::vector<double> mass, flow;  // grains below kYColumn and their mean v_y, per sample

 private:
  const Engine& engine_;
};

// Second half minus first half of a sampled series, in units of its error
// (gt::half_difference: twice the block-averaged error of the whole series'
// mean). The column's mass and flow speed fluctuate slowly: from a run of 535
// time units (2e8 collisions, docs/validation-engine.md) the integrated
// autocorrelation time is ~10 time units for the mass below y = 180 and ~2 for
// its mean v_y, i.e. ~100 and ~20 samples. The blocking analysis finds the
// block length past which block means are uncorrelated itself; the error
// counts only if that analysis converged (>= 8 blocks left), so a series too
// short for its correlation time fails rather than passing on a too-small
// error. This series is only ~10 of the mass's correlation times long, where
// blocking converges on a shorter tau (2.7 time units): the error is taken at
// the reference run's tau (gt::with_reference_tau) when that is longer, so the
// check does not pass or fail on which ~10 correlation times a trajectory drew.
gt::Comparison half_difference_check(const std::vector<double>& series, const char* what, double tau_ref_samples) {
  const gt::Measurement own = gt::half_difference(series, what);
  const gt::Measurement d = gt::with_reference_tau(own, tau_ref_samples);
  const gt::Comparison c = gt::compare(d, {0.0, 0.0, "no drift"}, gt::Tolerance{.n_sigma = 3.0});
  std::printf(
      "%s (second half - first half, %zu samples; blocking tau_int %.1f samples = %.2f time units, error at "
      "tau %.1f): %s\n",
      what, series.size(), own.tau, 0.1 * own.tau, d.tau, c.message.c_str());
  return c;
}

TEST(Chute, SieveInjectionAndSteadyFlowW50) {
  const Scene s = load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/chute-w50-mu0.9-p0.5.toml");
  ASSERT_EQ(s.p, 0.5);
  Engine e(s);
  ChuteWatch watch(e);
  e.attach(&watch);
  // Samples for the block averages: the flowing column does ~380 000
  // collisions per unit time, so a sample every 0.1 gives ~50 samples per
  // block of 2e6 collisions.
  e.set_sample_interval(0.1);
  // Transient: from the lattice the column falls, settles and reaches its
  // steady mass below y = 180 (~2345 grains) after ~7e6 collisions (t ~ 29).
  RunResult res = e.run({.collisions = 7'000'000});
  ASSERT_EQ(res.reason, StopReason::kCollisions) << res.message;
  constexpr int kBlocks = 20;
  constexpr std::uint64_t kBlock = 2'000'000;
  watch.measuring = true;
  for (int b = 0; b < kBlocks; ++b) {
    res = e.run({.collisions = kBlock});
    ASSERT_EQ(res.reason, StopReason::kCollisions) << "block " << b << ": " << res.message;
  }

  // Sieve: Bernoulli(p) per floor hit, independent of the dynamics (the
  // generator decides), so the reflected count is binomial(hits, p).
  const double n = static_cast<double>(watch.hits);
  const double frac = static_cast<double>(watch.reflected) / n;
  const double sigma_p = std::sqrt(s.p * (1 - s.p) / n);
  std::printf("sieve: %llu hits, reflected fraction %.4f (p = %.2f, binomial sigma %.4f)\n",
              static_cast<unsigned long long>(watch.hits), frac, s.p, sigma_p);
  ASSERT_GT(watch.hits, 1000u);
  EXPECT_NEAR(frac, s.p, 3 * sigma_p);
  EXPECT_EQ(watch.hits, e.counters().sieve_reflections + e.counters().sieve_escapes);

  // Injection: one per escape, each in the band, none overlapping.
  std::printf("injection: %llu grains, smallest distance / (r_i + r_j) = %.6f\n",
              static_cast<unsigned long long>(watch.injections), watch.min_ratio);
  EXPECT_EQ(watch.injections, e.counters().sieve_escapes);
  EXPECT_GT(watch.injections, 1000u);
  EXPECT_EQ(watch.misplaced, 0u);
  EXPECT_GE(watch.min_ratio, 1.0);

  // Steady flow: mass below y = 180 and mean v_y there, sampled every 0.1
  // over 4e7 collisions; first and second half agree within 3 sigma.
  ASSERT_GT(watch.mass.size(), 800u);
  // Reference taus (the 535-unit run above): ~10 time units for the mass, ~2
  // for v_y, i.e. 100 and 20 samples of 0.1.
  EXPECT_TRUE(half_difference_check(watch.mass, "grains below y = 180", 100.0).pass);
  EXPECT_TRUE(half_difference_check(watch.flow, "mean v_y below y = 180", 20.0).pass);
  // Flowing, not jammed or collapsed: grains move down at a finite speed.
  const gt::Measurement vy = gt::block_mean(watch.flow, "mean v_y below y = 180");
  std::printf("%s\n", gt::compare(vy, {0.0, 0.0, "at rest"}).message.c_str());
  EXPECT_TRUE(vy.converged);
  EXPECT_LT(vy.value + 3 * vy.error, 0.0);
}

}  // namespace
