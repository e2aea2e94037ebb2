// Statistical checks for validation tests (statistics.hpp): measurements from
// series and estimator results, the n-sigma comparison, chi^2 and KS.
#include "granular/testing/statistics.hpp"

#include <gsl/gsl_cdf.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "granular/estimators/estimator.hpp"

namespace granular::testing {
namespace {

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

std::string describe(const Measurement& m) {
  std::string s = (m.what.empty() ? std::string("measured") : m.what) + " = " + fmt("%.6g", m.value) + " +- " +
                  fmt("%.3g", m.error);
  if (std::isfinite(m.tau)) s += " (tau " + fmt("%.3g", m.tau) + ")";
  if (!m.converged) s += " [error not converged]";
  return s;
}

}  // namespace

Measurement from_blocking(const estimators::BlockingResult& r, std::string what) {
  return {r.mean, r.error, r.tau_int, r.converged, std::move(what)};
}

Measurement block_mean(std::span<const double> series, std::string what) {
  return from_blocking(estimators::block_average(series), std::move(what));
}

Measurement ratio_mean(std::span<const double> numerators, std::span<const double> denominators, std::string what) {
  return from_blocking(estimators::block_average_ratio(numerators, denominators), std::move(what));
}

Measurement weighted_mean(std::span<const double> values, std::span<const double> weights, std::string what) {
  return from_blocking(estimators::block_average_weighted(values, weights), std::move(what));
}

Measurement replica_mean(std::span<const double> x, std::string what) {
  Measurement m;
  m.what = std::move(what);
  const std::size_t n = x.size();
  if (n == 0) return m;
  double mean = 0.0;
  for (double v : x) mean += v;
  mean /= static_cast<double>(n);
  m.value = mean;
  if (n < 2) return m;
  double ss = 0.0;
  for (double v : x) ss += (v - mean) * (v - mean);
  m.error = std::sqrt(ss / static_cast<double>(n - 1) / static_cast<double>(n));
  m.tau = 0.5;
  m.converged = n >= estimators::kMinBlocks;
  return m;
}

Measurement half_difference(std::span<const double> series, std::string what) {
  const std::size_t h = series.size() / 2;
  const std::span<const double> first = series.first(h), second = series.subspan(series.size() - h, h);
  double ma = 0.0, mb = 0.0;
  for (double v : first) ma += v;
  for (double v : second) mb += v;
  ma /= static_cast<double>(h);
  mb /= static_cast<double>(h);
  std::vector<double> residual;
  residual.reserve(2 * h);
  for (double v : first) residual.push_back(v - ma);
  for (double v : second) residual.push_back(v - mb);
  Measurement m = from_blocking(estimators::block_average(residual), std::move(what));
  m.value = mb - ma;
  m.error *= 2.0;
  return m;
}

Measurement with_reference_tau(Measurement m, double tau_ref) {
  if (!(tau_ref > 0.0) || !(m.tau > 0.0)) {
    throw std::invalid_argument("with_reference_tau(" + m.what + "): needs tau_ref > 0 and a measured tau > 0 (got " +
                                std::to_string(tau_ref) + " and " + std::to_string(m.tau) + ")");
  }
  if (m.tau < tau_ref) {
    m.error *= std::sqrt(tau_ref / m.tau);
    m.tau = tau_ref;
  }
  return m;
}

Measurement result(const std::vector<estimators::NamedArray>& results, const std::string& name, std::size_t index) {
  const estimators::NamedArray& v = estimators::find_array(results, name);
  if (index >= v.size()) {
    throw std::out_of_range(name + "[" + std::to_string(index) + "]: the result has " + std::to_string(v.size()) +
                            " elements");
  }
  Measurement m;
  m.what = name;
  if (v.size() > 1) {
    m.what += '[';
    m.what += std::to_string(index);
    m.what += ']';
  }
  m.value = v.integer ? static_cast<double>(v.i64.at(index)) : v.f64.at(index);
  if (!v.statistical) throw std::out_of_range(name + " has no error bar (not a statistical result)");
  m.error = estimators::find_array(results, name + "_err").f64.at(index);
  m.tau = estimators::find_array(results, name + "_tau").f64.at(index);
  m.converged = estimators::find_array(results, name + "_converged").i64.at(index) != 0;
  return m;
}

Measurement result(const estimators::Estimator& estimator, const std::string& name, std::size_t index) {
  Measurement m = result(estimator.results(), name, index);
  m.what = estimator.name() + "/" + m.what;
  return m;
}

Comparison compare(const Measurement& m, const Reference& r, const Tolerance& tol) {
  Comparison c;
  c.difference = m.value - r.value;
  c.sigma = std::hypot(m.error, r.error);
  c.z = c.sigma > 0.0
            ? c.difference / c.sigma
            : (c.difference == 0.0 ? 0.0 : std::copysign(std::numeric_limits<double>::infinity(), c.difference));
  c.band = std::max(tol.n_sigma * c.sigma + tol.allowance, tol.floor);
  const bool finite = std::isfinite(c.difference) && std::isfinite(c.band);
  const bool converged = m.converged || !tol.require_converged;
  c.pass = finite && converged && std::abs(c.difference) <= c.band;
  std::string ref = (r.source.empty() ? std::string("reference") : r.source) + " " + fmt("%.6g", r.value);
  if (r.error > 0.0) ref += " +- " + fmt("%.3g", r.error);
  c.message = describe(m) + " against " + ref + ": difference " + fmt("%.3g", c.difference) + " = " + fmt("%.2f", c.z) +
              " sigma, allowed " + fmt("%.3g", c.band) + " (" + fmt("%g", tol.n_sigma) + " sigma";
  if (tol.allowance > 0.0) c.message += " + " + fmt("%.3g", tol.allowance);
  if (tol.floor > 0.0) c.message += ", at least " + fmt("%.3g", tol.floor);
  c.message += ")";
  if (!finite) c.message += ": not a finite comparison";
  if (!converged) c.message += ": the error did not converge (the run is too short for its correlation time)";
  return c;
}

Comparison compare(const Measurement& a, const Measurement& b, const Tolerance& tol) {
  Comparison c = compare(a, Reference{b.value, b.error, b.what.empty() ? "the other" : b.what}, tol);
  if (tol.require_converged && !b.converged && c.pass) {
    c.pass = false;
    c.message += ": the other's error did not converge";
  }
  return c;
}

GoodnessOfFit chi_square_counts(std::span<const double> observed, std::span<const double> expected, int fitted,
                                bool normalised, double min_expected) {
  if (observed.size() != expected.size()) {
    throw std::invalid_argument("chi_square_counts: " + std::to_string(observed.size()) + " observed bins but " +
                                std::to_string(expected.size()) + " expected");
  }
  // Merged bins: each closes once its expectation reaches min_expected; a
  // remainder below it joins the last closed bin.
  std::vector<double> om, em;
  double o = 0.0, e = 0.0;
  for (std::size_t k = 0; k < observed.size(); ++k) {
    if (!(expected[k] >= 0.0)) {
      throw std::invalid_argument("chi_square_counts: expected count of bin " + std::to_string(k) + " is negative");
    }
    o += observed[k];
    e += expected[k];
    if (e >= min_expected && e > 0.0) {
      om.push_back(o);
      em.push_back(e);
      o = e = 0.0;
    }
  }
  if (o > 0.0 || e > 0.0) {
    if (!em.empty()) {
      om.back() += o;
      em.back() += e;
    } else {
      om.push_back(o);
      em.push_back(e);
    }
  }
  GoodnessOfFit g;
  double chi2 = 0.0;
  for (std::size_t k = 0; k < em.size(); ++k) {
    // Counts where nothing was expected: the hypothesis is impossible.
    chi2 += em[k] > 0.0 ? (om[k] - em[k]) * (om[k] - em[k]) / em[k]
                        : (om[k] > 0.0 ? std::numeric_limits<double>::infinity() : 0.0);
  }
  const std::size_t bins = em.size();
  g.statistic = chi2;
  g.bins = bins;
  g.ndf = static_cast<double>(bins) - (normalised ? 1.0 : 0.0) - fitted;
  g.p_value = g.ndf > 0 ? gsl_cdf_chisq_Q(chi2, g.ndf) : kNaN;
  g.message = "chi^2 = " + fmt("%.4g", chi2) + " for " + fmt("%g", g.ndf) + " degrees of freedom (" +
              std::to_string(bins) + " bins): p = " + fmt("%.3g", g.p_value);
  return g;
}

GoodnessOfFit chi_square_cdf(std::span<const double> sample, std::span<const double> edges,
                             const std::function<double(double)>& cdf, int fitted, double min_expected) {
  for (std::size_t k = 1; k < edges.size(); ++k) {
    if (!(edges[k] > edges[k - 1]))
      throw std::invalid_argument("chi_square_cdf: edges must increase (edge " + std::to_string(k) + ")");
  }
  const std::size_t nb = edges.size() + 1;
  std::vector<double> count(nb, 0.0), expect(nb, 0.0);
  for (double x : sample) count[std::upper_bound(edges.begin(), edges.end(), x) - edges.begin()] += 1.0;
  const double n = static_cast<double>(sample.size());
  for (std::size_t k = 0; k < nb; ++k) {
    const double lo = k == 0 ? 0.0 : cdf(edges[k - 1]);
    const double hi = k == nb - 1 ? 1.0 : cdf(edges[k]);
    expect[k] = n * (hi - lo);
  }
  return chi_square_counts(count, expect, fitted, true, min_expected);
}

GoodnessOfFit chi_square_errors(std::span<const double> values, std::span<const double> errors,
                                std::span<const double> reference, int fitted) {
  if (values.size() != errors.size() || values.size() != reference.size()) {
    throw std::invalid_argument("chi_square_errors: values, errors and reference differ in length");
  }
  GoodnessOfFit g;
  double chi2 = 0.0;
  std::size_t bins = 0;
  for (std::size_t k = 0; k < values.size(); ++k) {
    if (!std::isfinite(values[k]) || !std::isfinite(errors[k]) || !(errors[k] > 0.0) || !std::isfinite(reference[k]))
      continue;
    const double d = (values[k] - reference[k]) / errors[k];
    chi2 += d * d;
    ++bins;
  }
  g.statistic = chi2;
  g.bins = bins;
  g.ndf = static_cast<double>(bins) - fitted;
  g.p_value = g.ndf > 0 ? gsl_cdf_chisq_Q(chi2, g.ndf) : kNaN;
  g.message = "chi^2 = " + fmt("%.4g", chi2) + " for " + fmt("%g", g.ndf) + " degrees of freedom (" +
              std::to_string(bins) + " points with errors): p = " + fmt("%.3g", g.p_value);
  return g;
}

double kolmogorov_q(double lambda) {
  if (lambda <= 0.0) return 1.0;
  // The alternating series converges fast for lambda > ~0.3; below, Q is 1 to
  // double precision (Q(0.3) = 1 - 9e-6 needs the terms; the sum handles it).
  if (lambda < 0.18) return 1.0;
  double sum = 0.0, sign = 1.0;
  for (int k = 1; k <= 200; ++k) {
    const double term = std::exp(-2.0 * k * k * lambda * lambda);
    sum += sign * term;
    if (term < 1e-17 * std::abs(sum)) break;
    sign = -sign;
  }
  return std::clamp(2.0 * sum, 0.0, 1.0);
}

GoodnessOfFit ks_test(std::span<const double> sample, const std::function<double(double)>& cdf, double n_eff) {
  std::vector<double> x(sample.begin(), sample.end());
  std::sort(x.begin(), x.end());
  const double n = static_cast<double>(x.size());
  double d = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    const double f = cdf(x[i]);
    d = std::max({d, f - static_cast<double>(i) / n, static_cast<double>(i + 1) / n - f});
  }
  GoodnessOfFit g;
  const double ne = n_eff > 0.0 ? n_eff : n;
  g.statistic = x.empty() ? kNaN : d;
  g.ndf = ne;
  g.bins = x.size();
  const double s = std::sqrt(ne);
  g.p_value = x.empty() ? kNaN : kolmogorov_q((s + 0.12 + 0.11 / s) * d);
  g.message = "KS distance D = " + fmt("%.4g", d) + " for " + std::to_string(x.size()) + " values" +
              (n_eff > 0.0 ? " (effective " + fmt("%.4g", ne) + ")" : "") + ": p = " + fmt("%.3g", g.p_value);
  return g;
}

}  // namespace granular::testing
