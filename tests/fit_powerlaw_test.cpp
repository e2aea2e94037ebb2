// Power-law fits on synthetic data with known answers: Pareto
// samples with alpha_density = 2.75 (the issue's and the paper's convention:
// the paper's alpha is the density exponent, see docs/fits.md), with and without a short-time cut-off and right-censoring;
// bootstrap coverage; the least-squares bias the issue reports; binned
// likelihood; goodness of fit; likelihood ratios; the survival model.
// Every generator has a fixed seed.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <random>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>
#include <gsl/gsl_errno.h>
#include <gsl/gsl_sf_erf.h>
#include <gsl/gsl_sf_expint.h>
#include <gsl/gsl_sf_gamma.h>

#include "granular/fit/powerlaw.hpp"
#include "granular/fit/survival_model.hpp"

namespace gf = granular::fit;

namespace {

constexpr double kAlpha = 2.75;  // density exponent of the synthetic Pareto samples

double uniform(std::mt19937_64& rng) { return (static_cast<double>(rng() >> 11) + 0.5) * 0x1.0p-53; }

// p(x) = (a-1)/x_min (x/x_min)^-a, x >= x_min.
std::vector<double> pareto(std::size_t n, double a, double x_min, std::mt19937_64& rng) {
  std::vector<double> x(n);
  for (auto& v : x) v = x_min * std::pow(uniform(rng), -1.0 / (a - 1.0));
  return x;
}

// A short-time cut-off: a fraction `body` of the samples is uniform in
// (0, x_min) (N(tau) flattens as tau -> 0), the rest Pareto above x_min.
std::vector<double> pareto_with_cutoff(std::size_t n, double a, double x_min, double body, std::mt19937_64& rng) {
  std::vector<double> x(n);
  for (auto& v : x) v = uniform(rng) < body ? x_min * uniform(rng) : x_min * std::pow(uniform(rng), -1.0 / (a - 1.0));
  return x;
}

// Any one data set misses a 90% interval with probability 0.1; the coverage
// tests check that rate. Single data sets are checked against 3 bootstrap
// standard deviations.
double boot_sd(const gf::PowerLawFit& f) {
  const auto& b = f.bootstrap_alpha;
  const double m = std::accumulate(b.begin(), b.end(), 0.0) / b.size();
  double s = 0.0;
  for (double v : b) s += (v - m) * (v - m);
  return std::sqrt(s / (b.size() - 1));
}

gf::PowerLawOptions no_bootstrap() {
  gf::PowerLawOptions o;
  o.bootstrap.replicates = 0;
  return o;
}

}  // namespace

// ---------------------------------------------------------------------------
// The closed form, Ceres and the convention.

TEST(PowerLaw, CeresAgreesWithClosedFormAndConventionIsExplicit) {
  std::mt19937_64 rng(1);
  const auto x = pareto(5000, kAlpha, 1.0, rng);
  gf::PowerLawOptions o = no_bootstrap();
  o.x_min.fixed = 1.0;
  const auto f = gf::fit_power_law(x, o);
  ASSERT_TRUE(f.converged) << f.message;
  double s = 0.0;
  for (double v : x) s += std::log(v);
  const double closed = 1.0 + static_cast<double>(x.size()) / s;
  EXPECT_NEAR(f.alpha_closed_form, closed, 1e-12);
  EXPECT_NEAR(f.alpha_density.value, closed, 1e-9);
  EXPECT_DOUBLE_EQ(f.alpha_survival.value, f.alpha_density.value - 1.0);
  EXPECT_DOUBLE_EQ(f.paper_alpha(), f.alpha_density.value);  // the paper's alpha is the density exponent
  EXPECT_NEAR(f.alpha_density.sigma, (f.alpha_density.value - 1.0) / std::sqrt(5000.0), 1e-12);
  EXPECT_EQ(f.n_tail, 5000u);
  EXPECT_EQ(f.x_min.value, 1.0);
  EXPECT_NEAR(f.alpha_density.value, kAlpha, 4.0 * f.alpha_density.sigma);
  // Log-likelihood of the pure law, by hand.
  const double a = f.alpha_density.value;
  EXPECT_NEAR(f.log_likelihood, 5000.0 * std::log(a - 1.0) - a * s, 1e-6);
}

TEST(PowerLaw, RecoversAlphaWithinBootstrapInterval) {
  std::mt19937_64 rng(2);
  const auto x = pareto(20000, kAlpha, 1.0, rng);
  gf::PowerLawOptions o;
  o.bootstrap.replicates = 100;
  const auto f = gf::fit_power_law(x, o);
  ASSERT_TRUE(f.converged) << f.message;
  EXPECT_NEAR(f.alpha_density.value, kAlpha, 3.0 * boot_sd(f)) << f.report();
  EXPECT_TRUE(f.alpha_density.contains(f.alpha_density.value));
  EXPECT_NEAR(f.alpha_survival.low, f.alpha_density.low - 1.0, 1e-15);
  EXPECT_EQ(f.alpha_density.level, 0.9);
  EXPECT_EQ(f.bootstrap_alpha.size() + f.bootstrap_failed, 100u);
  // x_min from a pure power law: the KS scan stays in the bulk of the data.
  EXPECT_LT(f.x_min.value, 2.0);
  EXPECT_GT(f.n_tail, 4000u);
}

TEST(PowerLaw, ShortTimeCutoffIsFoundByKsScan) {
  std::mt19937_64 rng(3);
  const auto x = pareto_with_cutoff(20000, kAlpha, 1.0, 0.5, rng);
  gf::PowerLawOptions o;
  o.bootstrap.replicates = 100;
  const auto f = gf::fit_power_law(x, o);
  ASSERT_TRUE(f.converged) << f.message;
  EXPECT_NEAR(f.alpha_density.value, kAlpha, 3.0 * boot_sd(f)) << f.report();
  EXPECT_GE(f.x_min.value, 0.95);  // the body below 1 is excluded
  EXPECT_LT(f.x_min.value, 2.0);
  // A fit forced to start in the body is far off (that is why x_min matters).
  gf::PowerLawOptions low = no_bootstrap();
  low.x_min.fixed = 0.1;
  const auto g = gf::fit_power_law(x, low);
  EXPECT_LT(g.alpha_density.value, 2.0);
  EXPECT_GT(g.ks, 3.0 * f.ks);
}

TEST(PowerLaw, RightCensoringIsUnbiased) {
  // Flights start uniformly in a window of length T and are cut at its end:
  // the censoring time C = T (1 - U) is independent of the flight length.
  std::mt19937_64 rng(4);
  const std::size_t n = 20000;
  std::vector<double> v(n);
  std::vector<std::uint8_t> c(n, 0);
  const double window = 6.0;
  std::size_t censored_tail = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double x = std::pow(uniform(rng), -1.0 / (kAlpha - 1.0));
    const double cut = 1.0 + window * uniform(rng);
    v[i] = std::min(x, cut);
    c[i] = x > cut;
    censored_tail += c[i];
  }
  ASSERT_GT(censored_tail, 1000u);
  gf::PowerLawOptions o;
  o.x_min.fixed = 1.0;
  o.bootstrap.replicates = 100;
  const auto f = gf::fit_power_law(gf::Samples{v, c, {}}, o);
  ASSERT_TRUE(f.converged) << f.message;
  EXPECT_EQ(f.n_tail_censored, censored_tail);
  EXPECT_NEAR(f.alpha_density.value, kAlpha, 3.0 * boot_sd(f)) << f.report();
  EXPECT_NEAR(f.alpha_density.value, kAlpha, 3.0 * f.alpha_density.sigma);
  EXPECT_NEAR(boot_sd(f), f.alpha_density.sigma, 0.3 * f.alpha_density.sigma);
  // Ignoring censoring (treating cut flights as complete) biases alpha up.
  const auto naive = gf::fit_power_law(v, o);
  EXPECT_GT(naive.alpha_density.value - kAlpha, 5.0 * naive.alpha_density.sigma);
  // With the KS scan too (Kaplan–Meier empirical survival).
  gf::PowerLawOptions scan = o;
  scan.x_min.fixed = gf::kNaN;
  scan.bootstrap.replicates = 0;
  const auto fs = gf::fit_power_law(gf::Samples{v, c, {}}, scan);
  ASSERT_TRUE(fs.converged) << fs.message;
  EXPECT_NEAR(fs.alpha_density.value, kAlpha, 4.0 * fs.alpha_density.sigma) << fs.report();
}

TEST(PowerLaw, CensoredAndCutoffTogether) {
  std::mt19937_64 rng(5);
  const std::size_t n = 20000;
  auto x = pareto_with_cutoff(n, kAlpha, 1.0, 0.4, rng);
  std::vector<std::uint8_t> c(n, 0);
  for (auto& v : x) {
    const double cut = 8.0 * uniform(rng);
    if (v > cut) {
      c[static_cast<std::size_t>(&v - x.data())] = 1;
      v = cut;
    }
  }
  gf::PowerLawOptions o;
  o.bootstrap.replicates = 100;
  const auto f = gf::fit_power_law(gf::Samples{x, c, {}}, o);
  ASSERT_TRUE(f.converged) << f.message;
  EXPECT_GT(f.n_tail_censored, 0u);
  EXPECT_NEAR(f.alpha_density.value, kAlpha, 3.0 * boot_sd(f)) << f.report();
  EXPECT_GE(f.x_min.value, 0.9);
}

// ---------------------------------------------------------------------------
// Coverage.
//
// (1) Asymptotic interval at known x_min: 1000 data sets of n = 2000, nominal
//     90%: the count inside is Binomial(1000, 0.9), sd 9.5; accept 3 sd
//     (870..930). Uncensored and censored.
// (2) Bootstrap percentile interval with x_min re-selected: per scenario 60
//     data sets of n = 1000, 100 replicates each (the budget of a unit test);
//     Binomial(60, 0.9) has sd 2.3: accept 3 sd below (>= 47); pooled over
//     the three scenarios 150..174.

TEST(PowerLawCoverage, AsymptoticIntervalAtKnownXmin) {
  for (bool censor : {false, true}) {
    std::mt19937_64 rng(censor ? 61 : 60);
    gf::PowerLawOptions o = no_bootstrap();
    o.x_min.fixed = 1.0;
    int inside = 0;
    for (int d = 0; d < 1000; ++d) {
      auto x = pareto(2000, kAlpha, 1.0, rng);
      std::vector<std::uint8_t> c(x.size(), 0);
      if (censor)
        for (std::size_t i = 0; i < x.size(); ++i) {
          const double cut = 1.0 + 5.0 * uniform(rng);
          if (x[i] > cut) x[i] = cut, c[i] = 1;
        }
      const auto f = gf::fit_power_law(gf::Samples{x, c, {}}, o);
      ASSERT_TRUE(f.converged);
      inside += f.alpha_density.contains(kAlpha);
    }
    EXPECT_GE(inside, 870) << (censor ? "censored" : "uncensored");
    EXPECT_LE(inside, 930) << (censor ? "censored" : "uncensored");
  }
}

TEST(PowerLawCoverage, BootstrapIntervalWithReselectedXmin) {
  // Three scenarios: pure Pareto; with a short-time cut-off (30% of the
  // samples uniform below x_min = 1); cut-off plus right-censoring.
  // (Measured over 300 data sets each: 0.883, 0.920, 0.937.)
  int pooled = 0;
  for (int scenario = 0; scenario < 3; ++scenario) {
    std::mt19937_64 rng(62 + scenario);
    gf::PowerLawOptions o;
    o.bootstrap.replicates = 100;
    int inside = 0;
    for (int d = 0; d < 60; ++d) {
      auto x = scenario == 0 ? pareto(1000, kAlpha, 1.0, rng) : pareto_with_cutoff(1000, kAlpha, 1.0, 0.3, rng);
      std::vector<std::uint8_t> c(x.size(), 0);
      if (scenario == 2)
        for (std::size_t i = 0; i < x.size(); ++i) {
          const double cut = 1.0 + 5.0 * uniform(rng);
          if (x[i] > cut) x[i] = cut, c[i] = 1;
        }
      o.bootstrap.seed = 1000 + static_cast<std::uint64_t>(d);
      const auto f = gf::fit_power_law(gf::Samples{x, c, {}}, o);
      ASSERT_TRUE(f.converged);
      inside += f.alpha_density.contains(kAlpha);
    }
    EXPECT_GE(inside, 47) << "scenario " << scenario;
    pooled += inside;
  }
  // Pooled: Binomial(180, 0.9), mean 162, sd 4.0: 3 sd either side.
  EXPECT_GE(pooled, 150);
  EXPECT_LE(pooled, 174);
}

// ---------------------------------------------------------------------------
// The bias reported in the issue: OLS on log bins 2.53 (n = 10^3) and 2.67
// (n = 10^5); ML 2.754 +- 0.056 and 2.750 +- 0.006. Averaged over data sets
// here: OLS (10 bins per decade) is low by more than its own scatter, ML is
// within 3 standard errors of its mean.

TEST(PowerLawBias, LeastSquaresOnLogBinsIsBiasedMaximumLikelihoodIsNot) {
  for (std::size_t n : {std::size_t{1000}, std::size_t{100000}}) {
    const int sets = n == 1000 ? 200 : 50;
    std::mt19937_64 rng(70 + n);
    std::vector<double> ols, ml;
    gf::PowerLawOptions o = no_bootstrap();
    o.x_min.fixed = 1.0;
    for (int d = 0; d < sets; ++d) {
      const auto x = pareto(n, kAlpha, 1.0, rng);
      const auto f = gf::fit_power_law_ols(x, 1.0, 10.0);
      ASSERT_TRUE(f.converged) << f.message;
      ols.push_back(f.alpha_density.value);
      ml.push_back(gf::fit_power_law(x, o).alpha_density.value);
    }
    auto mean = [](const std::vector<double>& v) { return std::accumulate(v.begin(), v.end(), 0.0) / v.size(); };
    auto sd = [&](const std::vector<double>& v) {
      const double m = mean(v);
      double s = 0;
      for (double x : v) s += (x - m) * (x - m);
      return std::sqrt(s / (v.size() - 1));
    };
    const double bias_ols = kAlpha - mean(ols);
    // Biased low: by more than 5 standard errors of the mean, by more than
    // three ML errors, and at n = 10^3 by more than OLS's own scatter (at
    // n = 10^5 its scatter, ~0.07, is as large as its bias: OLS is both biased
    // and ~15 times noisier than ML there).
    EXPECT_GT(bias_ols, 5.0 * sd(ols) / std::sqrt(sets)) << "n = " << n << ": OLS mean " << mean(ols);
    EXPECT_GT(bias_ols, 3.0 * sd(ml)) << "n = " << n;
    if (n == 1000) {
      EXPECT_GT(bias_ols, sd(ols)) << "OLS mean " << mean(ols) << " sd " << sd(ols);
    }
    EXPECT_NEAR(mean(ml), kAlpha, 3.0 * sd(ml) / std::sqrt(sets)) << "n = " << n;
    // ML's scatter is its asymptotic error (a - 1)/sqrt(n): 0.055 and 0.0055.
    EXPECT_NEAR(sd(ml), (kAlpha - 1.0) / std::sqrt(n), 0.35 * (kAlpha - 1.0) / std::sqrt(n));
    // The issue's numbers (single data sets) agree with our means to within
    // 4 standard errors of the mean (over 1000 / 100 sets we measure 2.532 and
    // 2.666; docs/fits.md).
    const double issue = n == 1000 ? 2.53 : 2.67;
    EXPECT_NEAR(mean(ols), issue, 4.0 * sd(ols) / std::sqrt(sets)) << "n = " << n;
    std::printf("n = %zu, %d sets: OLS %.3f (sd %.3f), ML %.4f (sd %.4f)\n", n, sets, mean(ols), sd(ols), mean(ml),
                sd(ml));
  }
}

// ---------------------------------------------------------------------------
// Groups, reproducibility, threads.

TEST(PowerLawBootstrap, GroupsWidenTheIntervalOfCorrelatedSamples) {
  // 100 "grains" of 200 free times each; each grain's times carry a common
  // scale factor (a slow grain flies longer): within-grain correlation.
  std::mt19937_64 rng(80);
  std::vector<double> x;
  std::vector<std::uint64_t> g;
  for (std::uint64_t grain = 0; grain < 100; ++grain) {
    const double scale = std::exp(0.8 * (uniform(rng) - 0.5));
    const double a = kAlpha + 0.6 * (uniform(rng) - 0.5);
    for (int k = 0; k < 200; ++k) {
      x.push_back(scale * std::pow(uniform(rng), -1.0 / (a - 1.0)));
      g.push_back(grain * 7 + 3);  // arbitrary ids
    }
  }
  gf::PowerLawOptions o;
  o.bootstrap.replicates = 100;
  o.x_min.fixed = 1.5;
  const auto iid = gf::fit_power_law(x, o);
  const auto grouped = gf::fit_power_law(gf::Samples{x, {}, g}, o);
  ASSERT_TRUE(iid.converged && grouped.converged);
  EXPECT_EQ(grouped.n_groups, 100u);
  const double w_iid = iid.alpha_density.high - iid.alpha_density.low;
  const double w_grp = grouped.alpha_density.high - grouped.alpha_density.low;
  EXPECT_GT(w_grp, 1.3 * w_iid) << iid.report() << grouped.report();
}

TEST(PowerLawBootstrap, ReproducibleAndIndependentOfThreads) {
  std::mt19937_64 rng(81);
  const auto x = pareto_with_cutoff(3000, kAlpha, 1.0, 0.3, rng);
  gf::PowerLawOptions o;
  o.bootstrap.replicates = 40;
  o.bootstrap.threads = 1;
  const auto a = gf::fit_power_law(x, o);
  o.bootstrap.threads = 3;
  const auto b = gf::fit_power_law(x, o);
  ASSERT_EQ(a.bootstrap_alpha.size(), b.bootstrap_alpha.size());
  for (std::size_t i = 0; i < a.bootstrap_alpha.size(); ++i) EXPECT_EQ(a.bootstrap_alpha[i], b.bootstrap_alpha[i]);
  EXPECT_EQ(a.alpha_density.low, b.alpha_density.low);
  o.bootstrap.seed = 99;
  const auto c = gf::fit_power_law(x, o);
  EXPECT_NE(a.alpha_density.low, c.alpha_density.low);
}

TEST(PowerLawBootstrap, ThinnedKsMatchesExactKs) {
  std::mt19937_64 rng(82);
  const auto x = pareto_with_cutoff(50000, kAlpha, 1.0, 0.3, rng);
  gf::PowerLawOptions exact = no_bootstrap(), thin = no_bootstrap();
  exact.x_min.ks_max_points = 0;
  thin.x_min.ks_max_points = 2000;
  const auto e = gf::fit_power_law(x, exact);
  const auto t = gf::fit_power_law(x, thin);
  EXPECT_LE(t.ks, e.ks + 1e-12);       // a lower bound of the same sup ...
  EXPECT_GE(t.ks, e.ks - 1.0 / 2000);  // ... within one stride's mass
  EXPECT_NEAR(t.alpha_density.value, e.alpha_density.value, 0.05);
}

// ---------------------------------------------------------------------------
// Failures say why; bad arguments throw.

TEST(PowerLawErrors, BadInputThrowsTooLittleDataReports) {
  const std::vector<double> bad = {1.0, -2.0, 3.0};
  EXPECT_THROW(gf::fit_power_law(bad), std::invalid_argument);
  const std::vector<double> ok = {1.0, 2.0, 3.0};
  const std::vector<std::uint8_t> flags = {0, 1};
  EXPECT_THROW(gf::fit_power_law(gf::Samples{ok, flags, {}}), std::invalid_argument);
  gf::PowerLawOptions o;
  o.bootstrap.level = 1.5;
  EXPECT_THROW(gf::fit_power_law(ok, o), std::invalid_argument);
  const auto f = gf::fit_power_law(ok);
  EXPECT_FALSE(f.converged);
  EXPECT_NE(f.message.find("min_tail"), std::string::npos) << f.message;
  EXPECT_TRUE(std::isnan(f.alpha_density.value));
}

// ---------------------------------------------------------------------------
// Binned likelihood (Virkar & Clauset 2014).

TEST(PowerLawBinned, RecoversAlphaFromLogBinnedHistogram) {
  std::mt19937_64 rng(90);
  const auto x = pareto_with_cutoff(50000, kAlpha, 1.0, 0.4, rng);
  auto edges = gf::log_edges(0.01, 1e4, 60);  // 10 bins per decade
  edges.back() = gf::kInf;                    // overflow bin
  std::vector<double> counts(60, 0.0);
  for (double v : x) {
    const auto it = std::upper_bound(edges.begin(), edges.end(), v);
    if (it != edges.begin()) counts[static_cast<std::size_t>(it - edges.begin()) - 1] += 1.0;
  }
  gf::PowerLawOptions o;
  o.bootstrap.replicates = 100;
  const auto f = gf::fit_power_law_binned(gf::Histogram{edges, counts}, o);
  ASSERT_TRUE(f.converged) << f.message;
  EXPECT_TRUE(f.alpha_density.contains(kAlpha)) << f.report();
  EXPECT_NEAR(f.alpha_density.value, kAlpha, 4.0 * f.alpha_density.sigma) << f.report();
  EXPECT_NEAR(f.x_min.value, 1.0, 0.3);
  EXPECT_DOUBLE_EQ(f.alpha_survival.value, f.alpha_density.value - 1.0);
  EXPECT_DOUBLE_EQ(f.paper_alpha(), f.alpha_density.value);
  // Its error is close to the continuous one (binning loses little).
  EXPECT_LT(f.alpha_density.sigma, 1.5 * (kAlpha - 1.0) / std::sqrt(f.n_tail));
}

TEST(PowerLawBinned, FixedXminAndFiniteLastEdge) {
  std::mt19937_64 rng(91);
  const auto x = pareto(20000, kAlpha, 1.0, rng);
  const auto edges = gf::log_edges(1.0, 100.0, 20);  // values above 100 are absent
  std::vector<double> counts(20, 0.0);
  for (double v : x)
    if (v < 100.0)
      counts[static_cast<std::size_t>(std::upper_bound(edges.begin(), edges.end(), v) - edges.begin()) - 1] += 1.0;
  gf::PowerLawOptions o = no_bootstrap();
  o.x_min.fixed = 1.0;
  const auto f = gf::fit_power_law_binned(gf::Histogram{edges, counts}, o);
  ASSERT_TRUE(f.converged) << f.message;
  EXPECT_NEAR(f.alpha_density.value, kAlpha, 3.0 * f.alpha_density.sigma) << f.report();
  EXPECT_EQ(f.bin_min, 0u);
}

// ---------------------------------------------------------------------------
// Goodness of fit and likelihood ratios.

TEST(PowerLawGof, PowerLawPassesExponentialFails) {
  gf::PowerLawOptions o = no_bootstrap();
  gf::GofOptions g;
  g.replicates = 100;
  {
    std::mt19937_64 rng(100);
    const auto x = pareto_with_cutoff(2000, kAlpha, 1.0, 0.3, rng);
    const auto f = gf::fit_power_law(x, o);
    const auto p = gf::power_law_gof(gf::Samples{x}, f, o, g);
    ASSERT_TRUE(p.converged) << p.message;
    EXPECT_GT(p.p_value, 0.1) << "p = " << p.p_value;
  }
  {
    std::mt19937_64 rng(101);
    std::vector<double> x(2000);
    for (auto& v : x) v = -std::log(uniform(rng));  // exponential
    gf::PowerLawOptions lo = o;
    lo.x_min.hi = 0.5;  // keep the tail long enough to see the curvature
    const auto f = gf::fit_power_law(x, lo);
    const auto p = gf::power_law_gof(gf::Samples{x}, f, lo, g);
    ASSERT_TRUE(p.converged) << p.message;
    EXPECT_LT(p.p_value, 0.1) << "p = " << p.p_value;
  }
}

TEST(PowerLawCompare, LikelihoodRatiosPickTheRightModel) {
  // Pareto data: the power law beats the exponential significantly; the
  // nested truncated law finds no cut-off.
  {
    std::mt19937_64 rng(110);
    const auto x = pareto(5000, kAlpha, 1.0, rng);
    gf::PowerLawOptions o = no_bootstrap();
    o.x_min.fixed = 1.0;
    const auto f = gf::fit_power_law(x, o);
    const auto c = gf::compare_power_law(gf::Samples{x}, f);
    ASSERT_TRUE(c.converged) << c.message << c.report();
    ASSERT_EQ(c.alternatives.size(), 3u);
    const auto& ex = c.alternatives[1];
    EXPECT_EQ(ex.model, gf::Alternative::exponential);
    EXPECT_GT(ex.R, 0.0);
    EXPECT_EQ(ex.verdict, "power law") << c.report();
    const auto& tr = c.alternatives[2];
    EXPECT_GE(tr.p_nested, 0.05) << c.report();
  }
  // Exponential data above x_min = 1: the exponential wins.
  {
    std::mt19937_64 rng(111);
    std::vector<double> x(5000);
    for (auto& v : x) v = 1.0 - std::log(uniform(rng)) / 0.7;
    gf::PowerLawOptions o = no_bootstrap();
    o.x_min.fixed = 1.0;
    const auto f = gf::fit_power_law(x, o);
    const auto c = gf::compare_power_law(gf::Samples{x}, f);
    ASSERT_TRUE(c.converged) << c.message;
    const auto& ex = c.alternatives[1];
    EXPECT_LT(ex.R, 0.0);
    EXPECT_EQ(ex.verdict, "alternative") << c.report();
    EXPECT_NEAR(ex.parameters[0], 0.7, 0.05);
  }
  // Power law with exponential cut-off x^-1.8 e^(-x/30): the truncated law wins
  // the nested test and recovers its parameters.
  {
    std::mt19937_64 rng(112);
    std::vector<double> x;
    while (x.size() < 20000) {  // rejection: Pareto(1.8) proposals, accept e^-(x-1)/30
      const double v = std::pow(uniform(rng), -1.0 / 0.8);
      if (uniform(rng) < std::exp(-(v - 1.0) / 30.0)) x.push_back(v);
    }
    gf::PowerLawOptions o = no_bootstrap();
    o.x_min.fixed = 1.0;
    const auto f = gf::fit_power_law(x, o);
    const auto c = gf::compare_power_law(gf::Samples{x}, f);
    const auto& tr = c.alternatives[2];
    ASSERT_TRUE(tr.converged) << tr.message;
    EXPECT_LT(tr.R, 0.0);
    EXPECT_LT(tr.p_nested, 1e-3) << c.report();
    EXPECT_EQ(tr.verdict, "alternative");
    EXPECT_NEAR(tr.parameters[0], 1.8, 0.1) << c.report();
    EXPECT_NEAR(tr.parameters[1], 1.0 / 30.0, 0.01) << c.report();
  }
}

TEST(PowerLawCompare, CensoredAndGroupedTail) {
  std::mt19937_64 rng(113);
  const std::size_t n = 6000;
  std::vector<double> x(n);
  std::vector<std::uint8_t> c(n, 0);
  std::vector<std::uint64_t> g(n);
  for (std::size_t i = 0; i < n; ++i) {
    x[i] = std::pow(uniform(rng), -1.0 / (kAlpha - 1.0));
    const double cut = 1.0 + 10.0 * uniform(rng);
    if (x[i] > cut) x[i] = cut, c[i] = 1;
    g[i] = i / 30;
  }
  gf::PowerLawOptions o = no_bootstrap();
  o.x_min.fixed = 1.0;
  const gf::Samples s{x, c, g};
  const auto f = gf::fit_power_law(s, o);
  const auto cmp = gf::compare_power_law(s, f);
  ASSERT_TRUE(cmp.converged) << cmp.message;
  EXPECT_NE(cmp.sigma_method.find("cluster"), std::string::npos);
  EXPECT_EQ(cmp.alternatives[1].verdict, "power law") << cmp.report();
  for (const auto& a : cmp.alternatives) EXPECT_TRUE(std::isfinite(a.normalised_R)) << cmp.report();
}

TEST(PowerLawCompare, UpperIncompleteGamma) {
  gsl_set_error_handler_off();
  for (double x : {1e-6, 0.01, 0.3, 1.0, 1.9, 2.5, 10.0, 60.0}) {
    // s = 1/2: sqrt(pi) erfc(sqrt x); s = 0: E1; s = -1, -2: x^(1-n) E_n(x).
    EXPECT_NEAR(gf::log_upper_gamma(0.5, x), std::log(std::sqrt(M_PI)) + gsl_sf_log_erfc(std::sqrt(x)), 1e-10) << x;
    EXPECT_NEAR(gf::log_upper_gamma(0.0, x), std::log(gsl_sf_expint_E1(x)), 1e-10) << x;
    EXPECT_NEAR(gf::log_upper_gamma(-1.0, x), std::log(gsl_sf_expint_En(2, x) / x), 1e-10) << x;
    EXPECT_NEAR(gf::log_upper_gamma(-2.0, x), std::log(gsl_sf_expint_En(3, x) / (x * x)), 1e-10) << x;
    // Non-integer s < 0 (the truncated law's 1 - alpha): the recurrence
    // Gamma(s+1, x) = s Gamma(s, x) + x^s e^-x from s = 0.25.
    const double s = -0.75;
    const double rec = (gsl_sf_gamma_inc(s + 1.0, x) - std::pow(x, s) * std::exp(-x)) / s;
    EXPECT_NEAR(gf::log_upper_gamma(s, x), std::log(rec), 1e-9) << x;
    // s > 1 (series branch).
    EXPECT_NEAR(gf::log_upper_gamma(3.5, x), std::log(gsl_sf_gamma_inc(3.5, x)), 1e-10) << x;
    // Near a pole (s = -2 + 1e-3, a = 2.999): two recurrence steps from s + 2.
    const double sp = -2.0 + 1e-3;
    const double g1 = (gsl_sf_gamma_inc(sp + 2.0, x) - std::pow(x, sp + 1.0) * std::exp(-x)) / (sp + 1.0);
    const double g0 = (g1 - std::pow(x, sp) * std::exp(-x)) / sp;
    EXPECT_NEAR(gf::log_upper_gamma(sp, x), std::log(g0), 1e-8) << x;
  }
  // The truncated law's typical argument: tiny lambda x_min.
  const double s = -1.75, x = 1e-9;
  const double rec = (gsl_sf_gamma_inc(s + 2.0, x) - std::pow(x, s + 1.0) * std::exp(-x)) / (s + 1.0);
  EXPECT_NEAR(gf::log_upper_gamma(s, x), std::log((rec - std::pow(x, s) * std::exp(-x)) / s), 1e-10);
}

// ---------------------------------------------------------------------------
// The paper's survival model with its short-time cut-off.

TEST(SurvivalModel, RecoversLomaxParameters) {
  // N(tau) = n (1 + tau/tau0)^-alpha with survival exponent alpha = 2.75: a test
  // of the model's parameter (alpha_survival). The number compared with the
  // paper is the density exponent alpha + 1 (paper_alpha()).
  std::mt19937_64 rng(120);
  const double alpha = 2.75, tau0 = 0.5;
  std::vector<double> x(100000);
  std::vector<std::uint64_t> g(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    x[i] = tau0 * (std::pow(uniform(rng), -1.0 / alpha) - 1.0);
    g[i] = i % 500;
  }
  const auto tau = gf::log_edges(1e-3, 100.0, 50);
  gf::SurvivalModelOptions o;
  o.bootstrap_replicates = 60;
  const auto f = gf::fit_survival_model(gf::Samples{x, {}, g}, tau, o);
  ASSERT_TRUE(f.converged) << f.message;
  EXPECT_TRUE(f.alpha_survival.contains(alpha)) << f.report();
  EXPECT_NEAR(f.alpha_survival.value, alpha, 0.1) << f.report();
  EXPECT_NEAR(f.tau0.value, tau0, 0.05) << f.report();
  EXPECT_NEAR(f.amplitude.value, 1e5, 500.0);
  EXPECT_DOUBLE_EQ(f.alpha_density.value, f.alpha_survival.value + 1.0);
  EXPECT_DOUBLE_EQ(f.paper_alpha(), f.alpha_density.value);
  EXPECT_GE(f.points, 20u);
  // From a histogram of the same samples (no bootstrap: covariance interval).
  std::vector<double> edges = gf::log_edges(1e-3, 1e3, 60), counts(60, 0.0);
  for (double v : x) {
    const auto it = std::upper_bound(edges.begin(), edges.end(), v);
    if (it != edges.begin() && it != edges.end()) counts[static_cast<std::size_t>(it - edges.begin()) - 1] += 1.0;
  }
  const auto h = gf::fit_survival_model(gf::survival_curve(gf::Histogram{edges, counts}));
  ASSERT_TRUE(h.converged) << h.message;
  EXPECT_NEAR(h.alpha_survival.value, alpha, 0.15) << h.report();
}
