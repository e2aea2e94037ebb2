// granular testing — statistical checks for validation tests (std only; the
// GoogleTest assertions and matchers built on them are in granular/testing.hpp).
//
// A measured value is a Measurement: value, standard error, integrated
// autocorrelation time and whether its error converged, taken from an
// estimator's results (<name>, <name>_err, <name>_tau, <name>_converged) or
// from a series by the library's block averaging (blocking.hpp). A reference
// value carries its own error. compare() decides "within n sigma":
//     |value - reference| <= max(n sqrt(err^2 + ref_err^2) + allowance, floor)
// and refuses a measurement whose error did not converge (its error bar is not
// trustworthy) unless told otherwise. docs/testing.md.
#pragma once

#include <cstddef>
#include <functional>
#include <limits>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "granular/estimators/blocking.hpp"
#include "granular/estimators/named_array.hpp"

namespace granular::estimators {
class Estimator;
}

namespace granular::testing {

inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Measurement {
  double value = kNaN;
  double error = kNaN;     // standard error of value
  double tau = kNaN;       // integrated autocorrelation time (estimator results: [time]; series: in samples)
  bool converged = false;  // the error is trustworthy (blocking test passed with >= 8 blocks)
  std::string what = {};   // what was measured, for messages
};

struct Reference {
  Reference() = default;
  // Reference{value}, Reference{value, error}, Reference{value, error, "source"}.
  Reference(double v, double e = 0.0, std::string s = {}) : value(v), error(e), source(std::move(s)) {}
  double value = kNaN;
  double error = 0.0;       // the reference's own standard error (0: exact)
  std::string source = {};  // where it comes from, for messages
};

// --- measurements ---------------------------------------------------------------

// From a block analysis (mean, error, tau_int, converged).
Measurement from_blocking(const estimators::BlockingResult& r, std::string what = "");
// The mean of a time series of equal-duration windows, error by block
// averaging (estimators::block_average).
Measurement block_mean(std::span<const double> series, std::string what = "");
// sum a / sum b over windows with the jackknife-influence error
// (estimators::block_average_ratio): a fraction of events, a per-event mean.
Measurement ratio_mean(std::span<const double> numerators, std::span<const double> denominators, std::string what = "");
// sum w x / sum w (estimators::block_average_weighted).
Measurement weighted_mean(std::span<const double> values, std::span<const double> weights, std::string what = "");
// The mean of independent replicas (no time order): error = sample standard
// deviation / sqrt(n); tau = 0.5 (uncorrelated); converged when n >= 8.
Measurement replica_mean(std::span<const double> replicas, std::string what = "");
// Stationarity of a time series: (mean of the second half) - (mean of the
// first half). Its error comes from one blocking analysis of the whole
// series' fluctuations about the mean of their own half (x_i - mean of i's
// half): for a stationary series whose correlation time is short against a
// half, each half's mean has twice the variance of the whole series' mean and
// the halves are independent, so the error is 2 x that blocked error of the
// mean. Subtracting each half's own mean keeps a step between the halves from
// inflating the error (as it would for the plain series), and blocking the
// whole series reaches twice the block length of blocking each half alone
// (Geweke's diagnostic, Bayesian Statistics 4, 169 (1992), with halves and a
// pooled blocking estimate in place of spectral densities). tau and
// converged are the pooled analysis'. Compare with 0.
Measurement half_difference(std::span<const double> series, std::string what = "");
// A measurement's error with an independently measured integrated
// autocorrelation time tau_ref (in m.tau's units): the variance of a mean is
// 2 tau s^2 / n, so when a longer reference run found a longer tau than the
// series' own blocking did, the error becomes err * sqrt(tau_ref / tau) and
// tau becomes tau_ref. A series only ~10 times as long as its slowest mode
// cannot resolve that mode, and its blocking analysis may still pass and
// converge (docs/testing.md). Unchanged when m.tau >= tau_ref; `converged`
// is kept. Throws std::invalid_argument unless tau_ref > 0 and m.tau > 0.
Measurement with_reference_tau(Measurement m, double tau_ref);
// Element `index` (row-major) of result `name` in an estimator's results:
// the value, <name>_err, <name>_tau, <name>_converged. Throws
// std::out_of_range naming what is missing.
Measurement result(const std::vector<estimators::NamedArray>& results, const std::string& name, std::size_t index = 0);
Measurement result(const estimators::Estimator& estimator, const std::string& name, std::size_t index = 0);

// --- within n sigma -------------------------------------------------------------

struct Tolerance {
  double n_sigma = 3.0;
  double allowance = 0.0;  // added to n sigma: a known systematic bound of the reference (absolute)
  double floor = 0.0;      // the band is at least this wide: a theory's accuracy when the statistics are finer
  bool require_converged = true;
};

struct Comparison {
  bool pass = false;
  double difference = kNaN;  // value - reference
  double sigma = kNaN;       // sqrt(err^2 + ref_err^2)
  double z = kNaN;           // difference / sigma
  double band = kNaN;        // the allowed |difference|
  std::string message = {};  // one line: the numbers and the verdict
};

Comparison compare(const Measurement& m, const Reference& r, const Tolerance& tol = {});
// Two measurements agree (e.g. two replicas, or a run and its restart).
Comparison compare(const Measurement& a, const Measurement& b, const Tolerance& tol = {});

// --- goodness of fit ------------------------------------------------------------

struct GoodnessOfFit {
  double statistic = kNaN;  // chi^2, or the KS distance D
  double ndf = kNaN;        // degrees of freedom (chi^2); the sample size used (KS)
  double p_value = kNaN;
  std::size_t bins = 0;      // bins used (chi^2, after merging); sample size (KS)
  std::string message = {};  // one line
};

// Pearson's chi^2 of counts against expected counts (same length, expected >
// 0). Adjacent bins are merged from the left until each has an expectation of
// at least min_expected (the chi^2 approximation needs it); ndf = bins - 1 -
// fitted when the expected counts were normalised to the observed total
// (normalised = true), bins - fitted otherwise. p = Q(chi^2, ndf) (GSL).
GoodnessOfFit chi_square_counts(std::span<const double> observed, std::span<const double> expected, int fitted = 0,
                                bool normalised = true, double min_expected = 5.0);
// chi^2 of a sample against a CDF over the bins cut at `edges` (interior
// edges, increasing: bins (-inf, e0), [e0, e1), ..., [e_last, inf)); expected
// counts n (F(hi) - F(lo)).
GoodnessOfFit chi_square_cdf(std::span<const double> sample, std::span<const double> edges,
                             const std::function<double(double)>& cdf, int fitted = 0, double min_expected = 5.0);
// chi^2 = sum ((value - reference) / error)^2 of a histogram (or any curve)
// with its own per-bin errors (e.g. an estimator's result and <name>_err),
// ndf = bins - fitted; bins with a non-finite value or error <= 0 are
// skipped. Treats the bins as independent.
GoodnessOfFit chi_square_errors(std::span<const double> values, std::span<const double> errors,
                                std::span<const double> reference, int fitted = 0);
// Kolmogorov-Smirnov test of a sample against a continuous CDF. The p-value
// is the asymptotic Kolmogorov distribution at (sqrt(n) + 0.12 + 0.11 /
// sqrt(n)) D (Stephens 1970), accurate for n >= ~35. The test assumes
// independent draws: for a correlated sample pass its effective size n_eff
// (e.g. n / (2 tau)); 0 uses the sample size.
GoodnessOfFit ks_test(std::span<const double> sample, const std::function<double(double)>& cdf, double n_eff = 0.0);
// Q_KS(lambda) = 2 sum_{k>=1} (-1)^(k-1) exp(-2 k^2 lambda^2): P(sqrt(n) D > lambda).
double kolmogorov_q(double lambda);

}  // namespace granular::testing
