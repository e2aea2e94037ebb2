// Block averaging (Flyvbjerg & Petersen 1989, level chosen by Jonsson 2018)
// against AR(1) series x_t = phi x_{t-1} + e_t with known statistics:
//   var x = 1 / (1 - phi^2), statistical inefficiency g = (1 + phi) / (1 - phi),
//   tau_int = g / 2 (in samples), var(mean) = g var x / n.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "granular/estimators/blocking.hpp"

namespace {

using granular::estimators::block_average;
using granular::estimators::BlockingResult;

std::vector<double> ar1(double phi, std::size_t n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> e(0.0, 1.0);
  std::vector<double> x(n);
  double v = e(rng) / std::sqrt(1.0 - phi * phi);  // stationary start
  for (std::size_t t = 0; t < n; ++t) {
    v = phi * v + e(rng);
    x[t] = v;
  }
  return x;
}

struct Ar1Case {
  double phi;
};

class Ar1 : public ::testing::TestWithParam<Ar1Case> {};

TEST_P(Ar1, ErrorAndTauMatchTheory) {
  const double phi = GetParam().phi;
  const std::size_t n = std::size_t(1) << 18;
  const std::vector<double> x = ar1(phi, n, 12345);
  const BlockingResult r = block_average(x);
  const double g = (1 + phi) / (1 - phi);
  const double err_true = std::sqrt(g / (1 - phi * phi) / static_cast<double>(n));
  std::printf(
      "phi %.2f: err %.5g (theory %.5g, naive %.5g), tau_int %.3f (theory %.3f), level %zu, blocks %zu, "
      "converged %d\n",
      phi, r.error, err_true, r.levels[0].error, r.tau_int, g / 2, r.level, r.blocks, r.converged);
  EXPECT_TRUE(r.converged);
  // At the chosen level with >= 64 blocks the error of the error is < ~10%;
  // blocking also underestimates slightly when blocks are only a few tau long.
  EXPECT_NEAR(r.error / err_true, 1.0, 0.15);
  EXPECT_NEAR(r.tau_int / (g / 2), 1.0, 0.3);
  EXPECT_NEAR(r.n_eff, static_cast<double>(n) / r.inefficiency, 1e-9 * static_cast<double>(n));
  if (phi > 0.5) {
    EXPECT_GT(r.error, 2.0 * r.levels[0].error);  // the naive error is far too small
  }
}

INSTANTIATE_TEST_SUITE_P(Series, Ar1, ::testing::Values(Ar1Case{0.0}, Ar1Case{0.5}, Ar1Case{0.9}, Ar1Case{0.98}),
                         [](const auto& info) {
                           return "phi" + std::to_string(int(std::lround(info.param.phi * 100)));
                         });

// Coverage: over many independent replicas the true mean (0) lies within
// 2 errors in about 95% of them.
TEST(Blocking, CoverageOfTwoErrorBars) {
  const double phi = 0.8;
  int inside = 0, total = 0;
  for (std::uint64_t seed = 1; seed <= 300; ++seed) {
    const BlockingResult r = block_average(ar1(phi, 4096, seed));
    if (!r.converged) continue;
    ++total;
    if (std::abs(r.mean) < 2.0 * r.error) ++inside;
  }
  const double frac = static_cast<double>(inside) / total;
  std::printf("coverage of 2 error bars: %.3f over %d replicas\n", frac, total);
  EXPECT_GT(total, 250);
  EXPECT_GT(frac, 0.88);
  EXPECT_LT(frac, 0.99);
}

// A drift (a run far shorter than its relaxation) never passes the test; a
// series too short to leave 8 blocks is never converged. (The test has little
// power on a few dozen values of a strongly correlated series: the flag is a
// necessary condition, not a proof; docs/estimators.md says so.)
TEST(Blocking, DriftAndShortSeriesAreNotConverged) {
  std::vector<double> ramp(256);
  for (std::size_t t = 0; t < ramp.size(); ++t) ramp[t] = 0.01 * static_cast<double>(t);
  EXPECT_FALSE(block_average(ramp).converged);
  EXPECT_FALSE(block_average(ar1(0.5, 6, 7)).converged);
  EXPECT_TRUE(block_average(ar1(0.0, 64, 7)).converged);
}

TEST(Blocking, ConstantSeries) {
  const std::vector<double> x(100, 3.5);
  const BlockingResult r = block_average(x);
  EXPECT_DOUBLE_EQ(r.mean, 3.5);
  EXPECT_EQ(r.error, 0.0);
  EXPECT_TRUE(r.converged);
}

TEST(Blocking, DegenerateLengths) {
  EXPECT_TRUE(std::isnan(block_average(std::vector<double>{}).mean));
  const BlockingResult one = block_average(std::vector<double>{2.0});
  EXPECT_DOUBLE_EQ(one.mean, 2.0);
  EXPECT_TRUE(std::isnan(one.error));
  EXPECT_FALSE(one.converged);
  const BlockingResult odd = block_average(std::vector<double>{1, 2, 3, 4, 5});
  EXPECT_DOUBLE_EQ(odd.mean, 3.0);
  EXPECT_EQ(odd.levels[0].blocks, 5u);
  EXPECT_EQ(odd.levels[1].blocks, 2u);  // the odd last value is dropped when pairing
}

}  // namespace
