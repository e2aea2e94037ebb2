// Flyvbjerg-Petersen blocking with Jonsson's (2018) automatic level choice;
// see blocking.hpp for the method and its references.
#include "granular/estimators/blocking.hpp"

#include <gsl/gsl_cdf.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace granular::estimators {

BlockingResult block_average(std::span<const double> series) {
  BlockingResult out;
  const std::size_t n = series.size();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  if (n == 0) {
    out.mean = out.error = nan;
    out.n_eff = 0.0;
    return out;
  }
  double mean = 0.0;
  for (double v : series) mean += v;
  mean /= static_cast<double>(n);
  out.mean = mean;
  if (n < 2) {
    out.error = nan;
    out.n_eff = 1.0;
    out.blocks = 1;
    return out;
  }

  // Deviations from the overall mean (kept at every level, as Jonsson does).
  std::vector<double> x(series.begin(), series.end());
  for (double& v : x) v -= mean;
  std::size_t len = n;
  while (len >= 2) {
    BlockingLevel lv;
    lv.blocks = len;
    double s = 0.0, g = 0.0;
    for (std::size_t i = 0; i < len; ++i) s += x[i] * x[i];
    for (std::size_t i = 0; i + 1 < len; ++i) g += x[i] * x[i + 1];
    lv.variance = s / static_cast<double>(len);
    lv.gamma1 = g / static_cast<double>(len);
    lv.error = std::sqrt(lv.variance / static_cast<double>(len));
    out.levels.push_back(lv);
    const std::size_t half = len / 2;
    for (std::size_t i = 0; i < half; ++i) x[i] = 0.5 * (x[2 * i] + x[2 * i + 1]);
    len = half;
  }
  const std::size_t d = out.levels.size();

  // Jonsson's test statistic, summed from the coarsest level down.
  std::vector<double> m(d, 0.0);
  double acc = 0.0;
  for (std::size_t k = d; k-- > 0;) {
    const BlockingLevel& lv = out.levels[k];
    const double r = lv.variance > 0.0 ? lv.gamma1 / lv.variance : 0.0;
    acc += static_cast<double>(lv.blocks) * r * r;
    m[k] = acc;
  }
  bool passed = false;
  std::size_t chosen = d - 1;
  for (std::size_t j = 0; j < d; ++j) {
    const double q = gsl_cdf_chisq_Pinv(0.95, static_cast<double>(d - j));
    // Jonsson's test has little power with a handful of blocks (a drift
    // passes it at 8 blocks), so the level must also show no lag-1
    // correlation beyond the one-sided 95% bound of white noise.
    const BlockingLevel& lj = out.levels[j];
    const double rho = lj.variance > 0.0 ? lj.gamma1 / lj.variance : 0.0;
    const bool white = rho < 1.645 / std::sqrt(static_cast<double>(lj.blocks));
    if (m[j] < q && white) {
      chosen = j;
      passed = true;
      break;
    }
  }
  const BlockingLevel& lv = out.levels[chosen];
  out.level = chosen;
  out.blocks = lv.blocks;
  out.error = lv.error;
  const double s0 = out.levels[0].variance;
  if (s0 > 0.0) {
    out.inefficiency = static_cast<double>(n) * lv.error * lv.error / s0;
  } else {
    out.inefficiency = 1.0;
  }
  out.n_eff = static_cast<double>(n) / out.inefficiency;
  out.tau_int = 0.5 * out.inefficiency;
  out.converged = passed && lv.blocks >= kMinBlocks;
  if (s0 == 0.0) out.converged = n >= kMinBlocks;
  return out;
}

BlockingResult block_average_ratio(std::span<const double> a, std::span<const double> b) {
  if (a.size() != b.size()) {
    throw std::invalid_argument("block_average_ratio: " + std::to_string(a.size()) + " numerators but " +
                                std::to_string(b.size()) + " denominators");
  }
  const std::size_t n = a.size();
  double sa = 0.0, sb = 0.0;
  for (std::size_t k = 0; k < n; ++k) {
    sa += a[k];
    sb += b[k];
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double r = sb != 0.0 ? sa / sb : nan;
  // The influence series, as Estimator::results() builds it from the sums.
  std::vector<double> x(n, 0.0);
  const double scale = n >= 2 ? static_cast<double>(n - 1) : 0.0;
  for (std::size_t k = 0; k < n; ++k) {
    const double rest = sb - b[k];
    x[k] = rest != 0.0 ? scale * (r - (sa - a[k]) / rest) : nan;
  }
  BlockingResult out = block_average(x);
  out.mean = r;
  if (!std::isfinite(r) || !std::isfinite(out.error)) {
    out.error = nan;
    out.converged = false;
  }
  return out;
}

BlockingResult block_average_weighted(std::span<const double> values, std::span<const double> weights) {
  if (values.size() != weights.size()) {
    throw std::invalid_argument("block_average_weighted: " + std::to_string(values.size()) + " values but " +
                                std::to_string(weights.size()) + " weights");
  }
  std::vector<double> wx(values.size());
  for (std::size_t k = 0; k < values.size(); ++k) wx[k] = weights[k] * values[k];
  return block_average_ratio(wx, weights);
}

}  // namespace granular::estimators
