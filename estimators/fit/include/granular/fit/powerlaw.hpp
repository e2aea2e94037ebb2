// granular fits — power-law tails: free times N(tau) and free paths.
//
// THE EXPONENT CONVENTION (read this first; docs/fits.md explains the choice)
//
//   The model fitted to raw samples is the continuous power law above x_min,
//       p(x) = (a - 1) / x_min * (x / x_min)^(-a),        x >= x_min,
//   whose survival function is
//       S(x) = P(X > x | X >= x_min) = (x / x_min)^(-(a - 1)).
//   Every result carries both exponents:
//       alpha_density  = a           (Clauset, Shalizi & Newman's alpha)
//       alpha_survival = a - 1       (the exponent of the survival function)
//   Denniston & Li (1999) report "the (unnormalized) probability N(tau) that a
//   grain survives a time tau without suffering a collision", N(tau) ~
//   tau^-alpha with alpha = 2.75 +- 0.05: the unnormalised histogram of free
//   times (a grain flies exactly tau, then collides), whose exponent is the
//   *density* exponent. So the number to compare with the paper's 2.75 is
//   `alpha_density` (`paper_alpha()`). The data back this: on the paper's
//   chute (W = 50, mu = 0.9, p = 0.5) the ML fit of the free times gives
//   alpha_density = 2.718 [2.675, 2.769] (alpha_survival = 1.718), and the
//   issue's synthetic "Pareto alpha = 2.75" is a density exponent too (its
//   quoted ML error 0.056 at n = 10^3 is (a - 1)/sqrt(n) with a = 2.75).
//   The survival reading of the paper's N(tau) would give alpha - 1.
//
// WHAT IS HERE
//   fit_power_law         maximum likelihood on raw values above x_min, x_min by
//                         Kolmogorov–Smirnov minimisation (Clauset, Shalizi &
//                         Newman, SIAM Rev. 51, 661 (2009)), right-censoring,
//                         bootstrap interval over groups (grains or time blocks)
//                         with x_min re-selected in every replicate.
//   power_law_gof         the semi-parametric bootstrap goodness-of-fit p-value
//                         of Clauset et al. (their Sec. 4.1).
//   compare_power_law     Vuong's normalised likelihood ratio against
//                         lognormal, exponential and power law with exponential
//                         cut-off ("truncated power law"), each fitted by ML above
//                         the same x_min (Clauset et al. Sec. 5).
//   fit_power_law_binned  the binned multinomial likelihood of Virkar & Clauset,
//                         Ann. Appl. Stat. 8, 89 (2014), for histograms only.
//   fit_power_law_ols     least squares on a log-binned density histogram — the
//                         biased estimator, kept only to document its bias.
// The paper's own model with its short-time cut-off is in survival_model.hpp.
//
// All likelihoods are minimised with Ceres (ceres::GradientProblemSolver) in
// unconstrained parameters: a = 1 + exp(u) for the power law.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "granular/fit/result.hpp"

namespace granular::fit {

// Raw samples: non-owning views of parallel arrays.
struct Samples {
  // The observations (free times or free paths); each must be finite and > 0.
  std::span<const double> values = {};
  // Empty (nothing censored) or one flag per value: nonzero means the value is
  // right-censored — the flight was still open when the window ended, so the
  // true value exceeds the recorded one. Censored values contribute log S(c)
  // to the likelihood instead of log p(x), and the empirical distribution is
  // the Kaplan–Meier estimator. Censoring is assumed independent of the value
  // (true for flights cut by the end of a window that started independently).
  std::span<const std::uint8_t> censored = {};
  // Empty (every sample its own group) or one id per value. The bootstrap
  // resamples whole groups with replacement: use the grain id (free times of
  // one grain are correlated) or the index of a time block.
  std::span<const std::uint64_t> groups = {};
};

// How x_min is chosen.
struct XminOptions {
  // If finite, x_min is this value (no scan; it needs no sample at it exactly).
  double fixed = kNaN;
  // Candidates are restricted to [lo, hi].
  double lo = 0.0;
  double hi = kInf;
  // At most this many candidates: all distinct uncensored values when there
  // are fewer; otherwise half on a uniform grid of quantiles and half with
  // geometrically spaced tail sizes (fine resolution where the tail is small).
  std::size_t max_candidates = 200;
  // A candidate needs at least this many uncensored samples >= x_min.
  std::size_t min_tail = 50;
  // The KS distance of a tail of n samples is evaluated at every
  // ceil(n / ks_max_points)-th order statistic (both sides of each step), so a
  // scan costs O(candidates * ks_max_points) after one sort. The thinned
  // distance is within one stride's probability mass (<= 1/ks_max_points) of
  // the exact one. 0 = always exact.
  std::size_t ks_max_points = 100000;

  void validate() const;  // throws std::invalid_argument naming the field
};

struct BootstrapOptions {
  std::size_t replicates = 200;   // 0: no bootstrap (interval from the asymptotic error)
  std::uint64_t seed = 20090201;  // replicate r uses std::mt19937_64(seed_seq{seed, r})
  double level = 0.9;             // two-sided level of the percentile interval
  bool reselect_x_min = true;     // re-run the KS scan in every replicate
  unsigned threads = 0;           // 0: std::thread::hardware_concurrency()
  // Results do not depend on `threads`: each replicate has its own generator.

  void validate() const;
};

struct PowerLawOptions {
  XminOptions x_min;
  BootstrapOptions bootstrap;
  SolverOptions solver;
};

struct PowerLawFit {
  // Exponents (see the convention above). alpha_density is the paper's alpha;
  // alpha_survival = alpha_density - 1 with the same sigma and interval
  // shifted by one.
  //   sigma: (a - 1) / sqrt(n_tail_observed), the asymptotic ML error at fixed
  //          x_min (exact Fisher information of the censored likelihood).
  //   [low, high]: bootstrap percentile interval (x_min re-selected) when
  //          replicates > 0, else value -+ z sigma.
  Estimate alpha_density;
  Estimate alpha_survival;
  // The window: x in [x_min, inf). x_min.value is the selected (or fixed)
  // x_min; its interval is the bootstrap spread of the re-selected x_min.
  Estimate x_min;
  std::size_t n_total = 0;          // samples given
  std::size_t n_tail = 0;           // samples >= x_min (observed + censored)
  std::size_t n_tail_censored = 0;  // censored samples >= x_min
  std::size_t n_groups = 0;         // distinct groups (n_total when none given)
  std::size_t n_candidates = 0;     // x_min candidates scanned (1 when fixed)
  double ks = kNaN;                 // KS distance of the fit in the tail
  double log_likelihood = kNaN;     // at the estimate, in the tail
  double alpha_closed_form = kNaN;  // 1 + n_obs / sum ln(x / x_min): Ceres' seed
  int iterations = 0;               // Ceres iterations of the final fit
  // Bootstrap replicates of alpha_density and x_min (successful ones only).
  std::vector<double> bootstrap_alpha;
  std::vector<double> bootstrap_x_min;
  std::size_t bootstrap_failed = 0;  // replicates with no admissible candidate
  bool converged = false;
  std::string message;  // why not, when !converged

  double paper_alpha() const { return alpha_density.value; }  // the paper's alpha (density)
  std::string report() const;                                 // a few lines a person can read
};

// Maximum-likelihood fit of the continuous power law above x_min.
// Cost: one sort (O(n log n)), then O(n + candidates * ks_max_points) for the
// scan and the same per bootstrap replicate (replicates reuse the sorted
// array with integer multiplicities instead of re-sorting).
PowerLawFit fit_power_law(const Samples& samples, const PowerLawOptions& options = {});
PowerLawFit fit_power_law(std::span<const double> values, const PowerLawOptions& options = {});

// ---------------------------------------------------------------------------
// Goodness of fit (Clauset et al. 2009, Sec. 4.1): synthetic data sets of the
// same size — a sample below x_min is drawn from the observed ones below
// x_min, one above from the fitted power law — are fitted exactly as the data
// were (x_min re-selected with the same options) and p is the fraction whose
// KS distance is at least the data's. p <= 0.1 rules the power law out.
// Censoring is imitated, not modelled: a synthetic tail value takes the
// censoring point of a randomly chosen censored tail sample with the observed
// censored fraction's probability (documented in docs/fits.md). Groups are
// ignored (the synthetic samples are independent).
struct GofOptions {
  std::size_t replicates = 200;  // p's standard error is sqrt(p(1-p)/replicates)
  std::uint64_t seed = 20090202;
  unsigned threads = 0;
  void validate() const;
};

struct GofResult {
  double p_value = kNaN;
  double p_sigma = kNaN;       // binomial standard error of p
  double ks = kNaN;            // the data's KS distance
  std::size_t replicates = 0;  // successful replicates
  std::size_t failed = 0;      // replicates that could not be fitted
  bool converged = false;
  std::string message;
};

GofResult power_law_gof(const Samples& samples, const PowerLawFit& fit, const PowerLawOptions& options = {},
                        const GofOptions& gof = {});

// ---------------------------------------------------------------------------
// Likelihood-ratio comparison (Vuong 1989; Clauset et al. 2009 Sec. 5).
// Above the fit's x_min, each alternative is fitted by ML (censoring as in
// the power-law fit) and R = sum_i [l_PL(i) - l_alt(i)] is computed over the
// tail samples. R > 0 favours the power law. The normalised ratio is
// R / sigma_R; with groups sigma_R is the cluster-robust standard deviation
// (sums over groups), else sqrt(n) times the standard deviation of the
// pointwise differences. p = erfc(|R/sigma_R| / sqrt 2): a small p means the
// sign of R is significant.
enum class Alternative { lognormal, exponential, truncated_power_law };

const char* name(Alternative a);

struct AlternativeFit {
  Alternative model = Alternative::exponential;
  // Parameters, in the order of `parameter_names`:
  //   lognormal:            mu, sigma        (of ln x, untruncated parent)
  //   exponential:          lambda           p ∝ exp(-lambda x)
  //   truncated_power_law:  alpha, lambda    p ∝ x^-alpha exp(-lambda x)
  std::vector<double> parameters;
  std::vector<std::string> parameter_names;
  double log_likelihood = kNaN;
  double R = kNaN;             // log-likelihood ratio PL - alternative
  double normalised_R = kNaN;  // R / sigma_R
  double p_value = kNaN;       // Vuong's two-sided p
  // Only for the nested truncated power law: the likelihood-ratio test of
  // lambda = 0, p = 0.5 P(chi2_1 > 2 (l_alt - l_PL)) (boundary of the space).
  double p_nested = kNaN;
  std::string verdict;  // "power law", "alternative" or "inconclusive"
  int iterations = 0;
  bool converged = false;
  std::string message;
};

struct CompareOptions {
  double p_threshold = 0.1;  // |R| significant when p < p_threshold
  SolverOptions solver;
  void validate() const;
};

struct PowerLawComparison {
  double x_min = kNaN;  // the window [x_min, inf) from the fit
  std::size_t n_tail = 0;
  std::string sigma_method;                  // "cluster-robust over N groups" or "iid"
  std::vector<AlternativeFit> alternatives;  // lognormal, exponential, truncated PL
  bool converged = false;                    // every alternative converged
  std::string message;
  std::string report() const;
};

PowerLawComparison compare_power_law(const Samples& samples, const PowerLawFit& fit,
                                     const CompareOptions& options = {});

// ---------------------------------------------------------------------------
// Binned data (Virkar & Clauset 2014). A histogram of counts h_i in bins
// [b_i, b_{i+1}) (log bins typically; the last edge may be +inf for an
// overflow bin). For x_min = b_j the tail bins i >= j have probabilities
//     P_i = (b_i^(1-a) - b_{i+1}^(1-a)) / b_j^(1-a)
// and the multinomial log-likelihood sum_i h_i ln P_i is maximised with Ceres.
// x_min is the edge minimising the KS distance between the binned empirical
// and model survival functions at the edges. The bootstrap draws multinomial
// histograms from the observed one (the samples behind a histogram are
// treated as independent). Censoring is not supported (histograms of
// completed flights).
struct Histogram {
  std::span<const double> edges;   // strictly increasing, edges[0] > 0, size counts+1
  std::span<const double> counts;  // >= 0 (weights allowed)
};

struct BinnedPowerLawFit {
  Estimate alpha_density;   // the paper's alpha; sigma from the observed Fisher information
  Estimate alpha_survival;  // alpha_density - 1
  Estimate x_min;           // an edge; interval = bootstrap spread
  std::size_t bin_min = 0;  // index of the first tail bin
  std::size_t n_bins_tail = 0;
  double n_total = 0.0;  // total count
  double n_tail = 0.0;   // count in the tail bins
  double ks = kNaN;
  double log_likelihood = kNaN;
  int iterations = 0;
  std::vector<double> bootstrap_alpha;
  std::size_t bootstrap_failed = 0;
  bool converged = false;
  std::string message;
  double paper_alpha() const { return alpha_density.value; }  // the paper's alpha (density)
  std::string report() const;
};

// x_min options apply to edges: `fixed` snaps to the nearest edge at or below
// it; `min_tail` counts the tail; `max_candidates` and `ks_max_points` are
// not used (every edge is a candidate).
BinnedPowerLawFit fit_power_law_binned(const Histogram& histogram, const PowerLawOptions& options = {});

// ---------------------------------------------------------------------------
// Ordinary least squares on a log-binned density histogram: the estimator the
// issue shows to be biased. `bins_per_decade` log bins start at x_min (values
// below are dropped) and end at the largest value; the density of each
// non-empty bin (count / width) is regressed, in logs, on the bin's geometric
// centre; empty bins are skipped (taking a log of zero is impossible — one
// source of the bias; the other is the weight the sparse tail bins get).
struct OlsPowerLawFit {
  Estimate alpha_density;  // minus the slope; sigma from the regression
  Estimate alpha_survival;
  double x_min = kNaN;
  double x_max = kNaN;
  std::size_t bins_used = 0;
  bool converged = false;
  std::string message;
};

OlsPowerLawFit fit_power_law_ols(std::span<const double> values, double x_min, double bins_per_decade = 10.0,
                                 double level = 0.9);

// ---------------------------------------------------------------------------
// Helpers.

// Log-spaced bin edges: n + 1 edges from lo to hi.
std::vector<double> log_edges(double lo, double hi, std::size_t n);

// The natural log of the upper incomplete gamma function Gamma(s, x) for real
// s and x > 0 (used by the truncated power law; exposed for testing).
double log_upper_gamma(double s, double x);

}  // namespace granular::fit
