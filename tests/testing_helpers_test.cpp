// The validation-test helpers themselves (granular/testing.hpp): chi^2 and
// KS p-values against tabulated values and their calibration under the null
// hypothesis, the power of each test, the ratio, weighted and
// half-difference estimators on synthetic data whose variance is known, the
// n-sigma comparison's boundaries, the matchers, and run_estimators.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "granular/granular.hpp"
#include "granular/testing.hpp"

namespace {

using namespace granular::testing;

// Uniform draws on [0, 1) from a fixed seed.
std::vector<double> uniform_sample(std::size_t n, std::uint64_t seed) {
  std::mt19937_64 gen(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> x(n);
  for (double& v : x) v = u(gen);
  return x;
}

double uniform_cdf(double x) { return x < 0 ? 0.0 : (x > 1 ? 1.0 : x); }

// --- chi^2 -------------------------------------------------------------------------

TEST(ChiSquare, PValuesMatchTabulatedQuantiles) {
  // The 95% quantiles of chi^2 with 1 and 10 degrees of freedom are 3.841459
  // and 18.307038 (Abramowitz & Stegun, Table 26.8). Two equal bins of 50
  // with observed 50 +- d give chi^2 = 2 d^2 / 50.
  const double d = std::sqrt(3.841459 * 25.0);
  const std::vector<double> obs{50 + d, 50 - d}, exp{50, 50};
  const GoodnessOfFit g = chi_square_counts(obs, exp);
  EXPECT_NEAR(g.statistic, 3.841459, 1e-9);
  EXPECT_EQ(g.ndf, 1.0);
  EXPECT_NEAR(g.p_value, 0.05, 1e-6);
  // Eleven bins of 100, one of them 100 + sqrt(18.307038 * 100): chi^2 = 18.307038, 10 dof.
  std::vector<double> o11(11, 100.0), e11(11, 100.0);
  o11[3] += std::sqrt(1830.7038);
  const GoodnessOfFit g11 = chi_square_counts(o11, e11, 0, /*normalised=*/true);
  EXPECT_NEAR(g11.p_value, 0.05, 1e-6);
  // Not normalised (the expectation fixed in advance): 11 degrees of
  // freedom, whose 95% quantile is 19.675 (same table), so p > 0.05.
  EXPECT_EQ(chi_square_counts(o11, e11, 0, false).ndf, 11.0);
  EXPECT_GT(chi_square_counts(o11, e11, 0, false).p_value, 0.05);
  // One fitted parameter takes one degree of freedom.
  EXPECT_EQ(chi_square_counts(o11, e11, 1).ndf, 9.0);
}

TEST(ChiSquare, SmallExpectationsAreMergedFromTheLeft) {
  // Expected 2, 2, 2, 10, 1: the first three merge (6), then 10, and the last
  // 1 joins the bin before it: two bins, 6 and 11.
  const std::vector<double> exp{2, 2, 2, 10, 1}, obs{1, 3, 2, 9, 2};
  const GoodnessOfFit g = chi_square_counts(obs, exp);
  EXPECT_EQ(g.bins, 2u);
  // By hand: (6 - 6)^2 / 6 + (11 - 11)^2 / 11 = 0.
  EXPECT_NEAR(g.statistic, 0.0, 1e-12);
}

TEST(ChiSquare, PValuesAreUniformUnderTheHypothesis) {
  // 400 samples of 1000 uniform draws, each binned in 10 equal bins: under
  // the hypothesis the p-values are uniform on [0, 1], checked with KS.
  std::vector<double> edges;
  for (int k = 1; k < 10; ++k) edges.push_back(k / 10.0);
  std::vector<double> p;
  for (int r = 0; r < 400; ++r) p.push_back(chi_square_cdf(uniform_sample(1000, 100 + r), edges, uniform_cdf).p_value);
  const GoodnessOfFit ks = ks_test(p, uniform_cdf);
  std::printf("chi^2 p-values under H0: %s\n", ks.message.c_str());
  EXPECT_THAT(ks, PValueAbove(1e-3));
}

TEST(ChiSquare, ErrorsFormAgainstAKnownCurve) {
  // Points drawn as reference + N(0, sigma_k): chi^2 / ndf near 1; shifted by
  // 3 sigma everywhere: rejected.
  std::mt19937_64 gen(7);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<double> v, e, ref, shifted;
  for (int k = 0; k < 200; ++k) {
    const double r = std::sin(0.1 * k), s = 0.01 * (1 + k % 5);
    ref.push_back(r);
    e.push_back(s);
    v.push_back(r + s * z(gen));
    shifted.push_back(v.back() + 3 * s);
  }
  EXPECT_THAT(chi_square_errors(v, e, ref), PValueAbove(1e-3));
  EXPECT_LT(chi_square_errors(shifted, e, ref).p_value, 1e-6);
}

// --- Kolmogorov-Smirnov ---------------------------------------------------------------

TEST(KolmogorovSmirnov, AsymptoticDistributionMatchesTabulatedCriticalValues) {
  // Critical values of sqrt(n) D for large n: 1.2238 (10%), 1.3581 (5%),
  // 1.6276 (1%) (Smirnov 1948; e.g. Massey, JASA 46, 68 (1951)).
  EXPECT_NEAR(kolmogorov_q(1.2238), 0.10, 2e-4);
  EXPECT_NEAR(kolmogorov_q(1.3581), 0.05, 2e-4);
  EXPECT_NEAR(kolmogorov_q(1.6276), 0.01, 2e-4);
  EXPECT_EQ(kolmogorov_q(0.0), 1.0);
}

TEST(KolmogorovSmirnov, UniformSampleAcceptedAndWrongCdfRejected) {
  const std::vector<double> x = uniform_sample(2000, 42);
  const GoodnessOfFit good = ks_test(x, uniform_cdf);
  std::printf("uniform: %s\n", good.message.c_str());
  EXPECT_THAT(good, PValueAbove(1e-3));
  // Power: F(x) = x^1.2 is 0.04 away from x at its worst; sqrt(2000) 0.04 = 1.8: rejected.
  const GoodnessOfFit bad = ks_test(x, [](double u) { return std::pow(uniform_cdf(u), 1.2); });
  EXPECT_LT(bad.p_value, 1e-3) << bad.message;
  // KS p-values under the hypothesis are uniform too (n = 200, 400 samples).
  std::vector<double> p;
  for (int r = 0; r < 400; ++r) p.push_back(ks_test(uniform_sample(200, 5000 + r), uniform_cdf).p_value);
  EXPECT_THAT(ks_test(p, uniform_cdf), PValueAbove(1e-3));
}

// --- ratio, weighted and half-difference estimators ----------------------------------

TEST(RatioEstimator, BinomialFractionHasItsKnownVariance) {
  // Windows with b_k ~ Poisson(100) events, a_k ~ Binomial(b_k, 0.3) of them
  // "reflected": R = sum a / sum b has variance p (1 - p) / sum b given the b.
  // Over 300 replicas of 256 windows: the mean reported error matches
  // sqrt(p (1 - p) / sum b) and z = (R - p) / error has mean square 1 (its
  // standard error sqrt(2 / 300) = 0.08 for a Gaussian z).
  constexpr double kP = 0.3;
  std::mt19937_64 gen(2024);
  std::poisson_distribution<int> events(100.0);
  double z2 = 0, ratio_of_errors = 0;
  constexpr int kReplicas = 300;
  for (int r = 0; r < kReplicas; ++r) {
    std::vector<double> a, b;
    double sb = 0;
    for (int k = 0; k < 256; ++k) {
      const int n = events(gen);
      std::binomial_distribution<int> hits(n, kP);
      b.push_back(n);
      a.push_back(hits(gen));
      sb += n;
    }
    const Measurement m = ratio_mean(a, b, "fraction");
    const double exact = std::sqrt(kP * (1 - kP) / sb);
    z2 += std::pow((m.value - kP) / m.error, 2) / kReplicas;
    ratio_of_errors += m.error / exact / kReplicas;
  }
  std::printf("binomial ratio: <z^2> = %.3f, <error / exact> = %.4f\n", z2, ratio_of_errors);
  EXPECT_NEAR(z2, 1.0, 3 * std::sqrt(2.0 / kReplicas));
  // The blocked error's own scatter is ~ 1 / sqrt(2 blocks) per replica (>= 8
  // blocks at the coarsest accepted level): its replica mean is within 5%.
  EXPECT_NEAR(ratio_of_errors, 1.0, 0.05);
}

TEST(RatioEstimator, CorrelatedSeriesGetsTheAR1Variance) {
  // x_k = phi x_{k-1} + e_k, phi = 0.8, var(e) = 1, with unit weights: the
  // ratio is the mean, whose variance for n >> tau is
  // (1 / n) var(x) (1 + phi) / (1 - phi), var(x) = 1 / (1 - phi^2). With unit
  // weights the influence series is exactly x_k - mean, so the ratio's error
  // is block_average's.
  constexpr double kPhi = 0.8;
  constexpr int kN = 4096, kReplicas = 200;
  const double exact = std::sqrt((1.0 / (1 - kPhi * kPhi)) * (1 + kPhi) / (1 - kPhi) / kN);
  std::mt19937_64 gen(99);
  std::normal_distribution<double> e(0.0, 1.0);
  double ratio_of_errors = 0;
  for (int r = 0; r < kReplicas; ++r) {
    std::vector<double> x(kN), w(kN, 1.0);
    double prev = e(gen) / std::sqrt(1 - kPhi * kPhi);
    for (double& v : x) v = prev = kPhi * prev + e(gen);
    const Measurement m = ratio_mean(x, w);
    const Measurement plain = block_mean(x);
    EXPECT_NEAR(m.value, plain.value, 1e-12);
    EXPECT_NEAR(m.error, plain.error, 1e-9 * plain.error);
    ratio_of_errors += m.error / exact / kReplicas;
  }
  std::printf("AR(1) ratio: <error / exact> = %.4f\n", ratio_of_errors);
  // Blocking at a finite level is biased low by O(tau / block length)
  // (Flyvbjerg & Petersen 1989): measured 0.93 here, where the replica mean
  // has a statistical error of ~0.015. A wrong weighting (e.g. an error of
  // the naive sqrt(var / n), 1/3 of the exact) fails.
  EXPECT_GT(ratio_of_errors, 0.85);
  EXPECT_LT(ratio_of_errors, 1.05);
}

TEST(WeightedEstimator, IsTheWeightedMean) {
  const std::vector<double> x{1, 2, 3, 4, 5, 6, 7, 8, 9, 10}, w{1, 0, 2, 1, 3, 1, 1, 2, 0, 1};
  double swx = 0, sw = 0;
  for (std::size_t k = 0; k < x.size(); ++k) {
    swx += w[k] * x[k];
    sw += w[k];
  }
  const Measurement m = weighted_mean(x, w);
  EXPECT_NEAR(m.value, swx / sw, 1e-14);
  EXPECT_TRUE(std::isfinite(m.error));
  EXPECT_THROW(weighted_mean(x, std::vector<double>(3, 1.0)), std::invalid_argument);
}

TEST(HalfDifference, StationaryNoisePassesAndAStepFails) {
  // White noise: z = d / error has mean square 1 over replicas; a step of 0.3
  // between the halves of 1024 unit-variance values (error
  // sqrt(2 / 512) = 0.0625) is ~5 sigma.
  std::mt19937_64 gen(3);
  std::normal_distribution<double> e(0.0, 1.0);
  double z2 = 0;
  constexpr int kReplicas = 300;
  for (int r = 0; r < kReplicas; ++r) {
    std::vector<double> x(1024);
    for (double& v : x) v = e(gen);
    const Measurement d = half_difference(x);
    z2 += std::pow(d.value / d.error, 2) / kReplicas;
  }
  EXPECT_NEAR(z2, 1.0, 3 * std::sqrt(2.0 / kReplicas));
  std::vector<double> step(1024);
  for (std::size_t k = 0; k < step.size(); ++k) step[k] = e(gen) + (k >= 512 ? 0.3 : 0.0);
  EXPECT_FALSE(within_sigma(half_difference(step, "step"), Reference{0.0}, 3.0));
}

TEST(WithReferenceTau, ScalesTheErrorToTheLongerCorrelationTime) {
  // err^2 = 2 tau s^2 / n (block_average's tau_int): tau 4 -> 16 doubles the error.
  const Measurement m{1.0, 0.1, 4.0, true, "m"};
  const Measurement longer = with_reference_tau(m, 16.0);
  EXPECT_DOUBLE_EQ(longer.error, 0.2);
  EXPECT_DOUBLE_EQ(longer.tau, 16.0);
  EXPECT_EQ(longer.value, 1.0);
  EXPECT_TRUE(longer.converged);
  // A reference tau no longer than the series' own changes nothing.
  const Measurement same = with_reference_tau(m, 2.0);
  EXPECT_EQ(same.error, 0.1);
  EXPECT_EQ(same.tau, 4.0);
  EXPECT_THROW(with_reference_tau(m, 0.0), std::invalid_argument);
  EXPECT_THROW(with_reference_tau(Measurement{1.0, 0.1, kNaN, false, "m"}, 1.0), std::invalid_argument);
  // On a series: block_mean's own error scaled by sqrt(tau_ref / tau).
  std::mt19937_64 gen(5);
  std::normal_distribution<double> e(0.0, 1.0);
  std::vector<double> x(4096);
  for (double& v : x) v = e(gen);
  const Measurement b = block_mean(x, "white");
  const Measurement r = with_reference_tau(b, 10.0 * b.tau);
  EXPECT_NEAR(r.error, b.error * std::sqrt(10.0), 1e-15 * r.error);
}

// --- the comparison -------------------------------------------------------------------

TEST(Compare, BandsAndConvergence) {
  const Measurement m{1.0, 0.1, 0.5, true, "m"};
  EXPECT_TRUE(within_sigma(m, Reference{1.29}, 3.0));
  EXPECT_FALSE(within_sigma(m, Reference{1.31}, 3.0));
  // The reference's own error adds in quadrature: sigma = 0.1 sqrt(2).
  EXPECT_TRUE(within_sigma(m, Reference{1.42, 0.1}, 3.0));
  EXPECT_FALSE(within_sigma(m, Reference{1.43, 0.1}, 3.0));
  // allowance adds, floor is a lower bound of the band.
  EXPECT_TRUE(within_sigma(m, Reference{1.39}, Tolerance{.n_sigma = 3, .allowance = 0.1}));
  EXPECT_TRUE(within_sigma(m, Reference{1.49}, Tolerance{.n_sigma = 3, .floor = 0.5}));
  EXPECT_FALSE(within_sigma(m, Reference{1.51}, Tolerance{.n_sigma = 3, .floor = 0.5}));
  // An error that did not converge is not trusted, unless told.
  Measurement raw = m;
  raw.converged = false;
  EXPECT_FALSE(within_sigma(raw, Reference{1.0}, 3.0));
  EXPECT_TRUE(within_sigma(raw, Reference{1.0}, Tolerance{.require_converged = false}));
  // NaN never passes.
  EXPECT_FALSE(within_sigma(Measurement{kNaN, 0.1, 0.5, true, "nan"}, Reference{1.0}, 3.0));
  // The matcher says the same, with the numbers in the explanation.
  EXPECT_THAT(m, WithinSigmaOf(Reference{1.2}, 3.0));
  EXPECT_THAT(m, ::testing::Not(WithinSigmaOf(Reference{2.0}, 3.0)));
  const Comparison c = compare(m, Reference{1.2, 0.0, "theory"});
  EXPECT_NE(c.message.find("theory"), std::string::npos) << c.message;
  EXPECT_NEAR(c.z, -2.0, 1e-12);  // (1.0 - 1.2) / 0.1
}

// --- run_estimators ---------------------------------------------------------------------

TEST(RunEstimators, PeriodicGasDensityIsExact) {
  // The shipped periodic gas (200 grains in 40 x 40) measured in one cell:
  // the number density is N / A in every window, so its mean is exact and
  // its error 0 (to rounding).
  const granular::Scene s =
      granular::load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/periodic-elastic.toml");
  const RunOutput run = run_estimators(
      s, {.transient = 20000, .collisions = 100000, .estimators = "profiles", .options = {{"cells", "1,1"}}});
  EXPECT_EQ(run.measured.reason, granular::StopReason::kCollisions);
  const Measurement n = run.get("profiles", "number_density");
  std::printf("%s\n", compare(n, Reference{200.0 / 1600.0, 0.0, "N / A"}).message.c_str());
  EXPECT_NEAR(n.value, 200.0 / 1600.0, 1e-12);
  EXPECT_LT(n.error, 1e-12);
  EXPECT_THROW(run.get("profiles", "no_such_result"), std::out_of_range);
  EXPECT_THROW(run.estimator("energy"), std::out_of_range);
  EXPECT_THROW(run_estimators(s, {.collisions = 10, .estimators = "nosuch"}), granular::estimators::ConfigError);
}

}  // namespace
