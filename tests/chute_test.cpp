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
#include <gsl/gsl_statistics_double.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <string>
#include <vector>

#include "granular/granular.hpp"

namespace {

using namespace granular;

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

  void on_sample(const Sample& st) override {
    if (!measuring) return;
    double n = 0, vy = 0;
    for (std::size_t i = 0; i < st.r.size(); ++i) {
      if (st.r[i].y < kYColumn) {
        n += 1;
        vy += st.v[i].y;
      }
    }
    block_n_ += n;
    block_vy_ += vy / n;
    ++block_samples_;
  }

  void end_block() {
    mass.push_back(block_n_ / block_samples_);
    flow.push_back(block_vy_ / block_samples_);
    block_n_ = block_vy_ = 0;
    block_samples_ = 0;
  }

  bool measuring = false;
  std::uint64_t hits = 0, reflected = 0, injections = 0, misplaced = 0;
  double min_ratio = std::numeric_limits<double>::infinity();
  std::vector<double> mass, flow;  // per-block means

 private:
  const Engine& engine_;
  double block_n_ = 0, block_vy_ = 0;
  int block_samples_ = 0;
};

struct Estimate {
  double mean = 0, err = 0;
};
// Mean of block means and its standard error (stddev / sqrt(nblocks)).
Estimate block_estimate(const double* x, std::size_t n) {
  const double m = gsl_stats_mean(x, 1, n);
  return {m, gsl_stats_sd_m(x, 1, n, m) / std::sqrt(static_cast<double>(n))};
}

// First half vs second half of the blocks: returns |difference| / combined
// error. The column's mass and flow speed fluctuate slowly: from a run of 535
// time units (2e8 collisions, docs/validation-engine.md) the integrated
// autocorrelation time is ~10 time units for the mass below y = 180 and ~2 for
// its mean v_y, while a block of 2e6 collisions lasts ~5.2. Consecutive block
// means are then correlated and stddev / sqrt(nblocks) underestimates the
// error (by ~2.2x for the mass, measured on 10 windows of that run). The
// error of each half is therefore multiplied by sqrt(g), the statistical
// inefficiency of an AR(1) series, g = (1 + r1) / (1 - r1), with r1 the lag-1
// autocorrelation of the 20 block means (g >= 1); on the same windows this
// brings the rms of the statistic to ~1.0.
double half_difference_in_sigma(const std::vector<double>& blocks, const char* what) {
  const std::size_t n = blocks.size(), h = n / 2;
  const double m = gsl_stats_mean(blocks.data(), 1, n);
  const double r1 = gsl_stats_lag1_autocorrelation_m(blocks.data(), 1, n, m);
  const double g = std::max(1.0, (1 + r1) / (1 - r1));
  const Estimate a = block_estimate(blocks.data(), h), b = block_estimate(blocks.data() + h, h);
  const double naive = std::hypot(a.err, b.err), sigma = naive * std::sqrt(g);
  std::printf("%s: first half %.4f, second half %.4f, difference %.4f; naive error %.4f, lag-1 r = %.2f, "
              "g = %.2f: %.2f sigma\n",
              what, a.mean, b.mean, b.mean - a.mean, naive, r1, g, std::abs(a.mean - b.mean) / sigma);
  return std::abs(a.mean - b.mean) / sigma;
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
    watch.end_block();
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

  // Steady flow: mass below y = 180 and mean v_y there, per block of 2e6
  // collisions; first and second half agree within 3 combined standard errors.
  ASSERT_EQ(watch.mass.size(), static_cast<std::size_t>(kBlocks));
  EXPECT_LT(half_difference_in_sigma(watch.mass, "grains below y = 180"), 3.0);
  EXPECT_LT(half_difference_in_sigma(watch.flow, "mean v_y below y = 180"), 3.0);
  // Flowing, not jammed or collapsed: grains move down at a finite speed.
  const Estimate vy = block_estimate(watch.flow.data(), watch.flow.size());
  EXPECT_LT(vy.mean + 3 * vy.err, 0.0);
}

}  // namespace
