// granular estimators — error bars of time averages by block averaging.
//
// A time average is estimated from a series x_1 .. x_n of per-window values
// (equal-duration windows of simulated time). Neighbouring windows are
// correlated, so the naive standard error sqrt(var / n) is too small; it is
// never reported as an error. Instead (Flyvbjerg & Petersen, J. Chem. Phys. 91,
// 461 (1989)) the series is repeatedly blocked, x'_i = (x_{2i} + x_{2i+1}) / 2
// (an odd last element is dropped), and the variance of the mean is estimated
// at every level k as s_k / n_k (s_k the population variance of the level-k
// series, n_k its length). The level is chosen automatically by the test of
// Jonsson, Phys. Rev. E 98, 043304 (2018): with gamma_k the lag-1
// autocovariance of level k and
//     M_j = sum_{k=j}^{d-1} n_k (gamma_k / s_k)^2,
// the chosen level is the smallest j with M_j below the 95% quantile of the
// chi-square distribution with d - j degrees of freedom (d = levels computed)
// and whose lag-1 autocorrelation gamma_j / s_j is below 1.645 / sqrt(n_j),
// the one-sided 95% bound for white noise (the M test alone has little power
// with few blocks: a linear drift passes it at 8 blocks).
//
// From the chosen level follow the statistical inefficiency
// g = n var_mean / s_0 (= 2 tau_int in units of windows), the effective number
// of independent samples n / g and the integrated autocorrelation time
// tau_int = g / 2 windows. The estimate is flagged not converged when the test
// never passes (the series is too short for its correlation time) or when
// fewer than kMinBlocks blocks remain at the chosen level.
#pragma once

#include <cstddef>
#include <span>
#include <vector>

namespace granular::estimators {

struct BlockingLevel {
  std::size_t blocks = 0;  // n_k, the length of the series at this level
  double variance = 0.0;   // s_k, population variance of the level-k series
  double gamma1 = 0.0;     // lag-1 autocovariance (sum over n_k - 1 pairs, divided by n_k)
  double error = 0.0;      // sqrt(s_k / n_k): standard error if level k were uncorrelated
};

struct BlockingResult {
  double mean = 0.0;          // mean of the series
  double error = 0.0;         // standard error of the mean at the chosen level (NaN if n < 2)
  std::size_t level = 0;      // chosen level
  std::size_t blocks = 0;     // blocks at the chosen level
  double inefficiency = 1.0;  // g = n var_mean / s_0 (1 for uncorrelated data)
  double n_eff = 0.0;         // n / g
  double tau_int = 0.5;       // g / 2, in units of the series' spacing (windows)
  bool converged = false;     // Jonsson's test passed with >= kMinBlocks blocks left
  std::vector<BlockingLevel> levels;
};

inline constexpr std::size_t kMinBlocks = 8;

// The full analysis of one series. A constant series has error 0 and is
// converged when it has at least kMinBlocks values.
BlockingResult block_average(std::span<const double> series);

// A ratio of sums over windows, R = sum_k a_k / sum_k b_k (e.g. the fraction
// of floor hits reflected: a_k reflected and b_k all hits of window k; or a
// per-collision average: a_k a sum over the collisions of window k and b_k
// their count). The error is the one the estimators report: the jackknife
// influence series x_k = (n - 1) (R - R_{-k}), R_{-k} the ratio without window
// k, is blocked as above (to first order x_k = (a_k - R b_k) / mean(b), the
// delta method with each window's own weight). mean is R; level, blocks,
// tau_int and converged are those of the influence series. Windows with
// b_k = 0 count (they carry no weight but are part of the time series). NaN
// error when n < 2 or sum b = 0; throws std::invalid_argument when the spans'
// lengths differ.
BlockingResult block_average_ratio(std::span<const double> numerators, std::span<const double> denominators);

// The weighted mean sum_k w_k x_k / sum_k w_k of a series with weights w_k >= 0
// (e.g. per-window means of a varying number of events, w_k the count):
// block_average_ratio(w x, w).
BlockingResult block_average_weighted(std::span<const double> values, std::span<const double> weights);

}  // namespace granular::estimators
