// granular fits — power law from a histogram: the binned multinomial
// likelihood of Virkar & Clauset, Ann. Appl. Stat. 8, 89 (2014), and the
// (biased) least-squares fit on log bins kept to document its bias.
//
// Bin probabilities in the tail j.. of edges b, with r_i = ln(b_i / b_j) and
// b = a - 1 > 0, written so that nothing cancels:
//   ln P_i = -b r_i + log1p(-exp(-b (r_{i+1} - r_i))) - log1p(-exp(-b r_K))
// (r_K = ln(b_K / b_j) for the last edge; the last term is 0 when b_K = inf).
#include "granular/fit/powerlaw.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include <gsl/gsl_randist.h>
#include <gsl/gsl_rng.h>

#include "detail.hpp"
#include "minimise.hpp"

namespace granular::fit {

using detail::fmt;

namespace {

struct BinnedTail {
  std::vector<double> r;  // r_i for i = j .. K (size bins + 1; last may be inf)
  std::vector<double> h;  // counts of tail bins
  double n = 0.0;
};

// Mean negative multinomial log-likelihood in u = ln(a - 1).
struct BinnedNll {
  const BinnedTail* t;
  template <class T>
  bool operator()(const T* u, T* cost) const {
    using std::exp;
    using std::log1p;
    const T b = exp(u[0]);
    const std::size_t k = t->h.size();
    const double rk = t->r[k];
    const T norm = std::isinf(rk) ? T(0.0) : log1p(-exp(-b * rk));
    T sum(0.0);
    for (std::size_t i = 0; i < k; ++i) {
      if (t->h[i] == 0.0) continue;
      const double dr = t->r[i + 1] - t->r[i];
      const T lp = std::isinf(dr) ? -b * t->r[i] : -b * t->r[i] + log1p(-exp(-b * dr));
      sum += t->h[i] * (lp - norm);
    }
    *cost = -sum / t->n;
    return true;
  }
};

double binned_loglik(const BinnedTail& t, double a) {
  double c = 0.0;
  const double u = std::log(a - 1.0);
  BinnedNll{&t}(&u, &c);
  return -c * t.n;
}

BinnedTail make_tail(std::span<const double> edges, std::span<const double> counts, std::size_t j) {
  BinnedTail t;
  const double l0 = std::log(edges[j]);
  for (std::size_t i = j; i < edges.size(); ++i) t.r.push_back(std::isinf(edges[i]) ? kInf : std::log(edges[i]) - l0);
  t.h.assign(counts.begin() + static_cast<std::ptrdiff_t>(j), counts.end());
  t.n = std::accumulate(t.h.begin(), t.h.end(), 0.0);
  return t;
}

// Seed: the continuous closed form at the bins' geometric centres.
double seed_alpha(const BinnedTail& t) {
  double s = 0.0;
  for (std::size_t i = 0; i < t.h.size(); ++i) {
    const double dr = t.r[i + 1] - t.r[i];
    const double centre = std::isinf(dr) ? t.r[i] + 1.0 : t.r[i] + 0.5 * dr;
    s += t.h[i] * centre;
  }
  return s > 0.0 ? 1.0 + t.n / s : 2.0;
}

struct BinnedOne {
  bool ok = false;
  double alpha = kNaN, ks = kNaN;
  int iterations = 0;
  std::string message;
};

BinnedOne fit_tail(const BinnedTail& t, const SolverOptions& so) {
  BinnedOne o;
  if (t.n <= 0.0 || t.h.size() < 2) {
    o.message = "fewer than two tail bins";
    return o;
  }
  const auto m = detail::minimise_autodiff<1>(BinnedNll{&t}, {std::log(seed_alpha(t) - 1.0)}, so);
  o.iterations = m.iterations;
  if (!m.converged) {
    o.message = m.message;
    return o;
  }
  o.ok = true;
  o.alpha = 1.0 + std::exp(m.x[0]);
  // KS at the edges: empirical vs model survival (normalised to the window).
  const double b = o.alpha - 1.0;
  const double rk = t.r.back();
  const double tail_k = std::isinf(rk) ? 0.0 : std::exp(-b * rk);
  double above = t.n, d = 0.0;
  for (std::size_t i = 0; i < t.h.size(); ++i) {
    const double model = (std::exp(-b * t.r[i]) - tail_k) / (1.0 - tail_k);
    d = std::max(d, std::abs(above / t.n - model));
    above -= t.h[i];
  }
  o.ks = d;
  return o;
}

struct BinnedScan {
  bool ok = false;
  std::size_t j = 0;
  BinnedOne one;
  std::string message;
};

BinnedScan scan_binned(std::span<const double> edges, std::span<const double> counts, const XminOptions& xo,
                       const SolverOptions& so) {
  BinnedScan best;
  const std::size_t k = counts.size();
  std::vector<double> tail_count(k + 1, 0.0);
  for (std::size_t i = k; i-- > 0;) tail_count[i] = tail_count[i + 1] + counts[i];
  std::size_t j_lo = 0, j_hi = k;
  if (std::isfinite(xo.fixed)) {
    const auto it = std::upper_bound(edges.begin(), edges.end(), xo.fixed);
    j_lo = it == edges.begin() ? 0 : static_cast<std::size_t>(it - edges.begin()) - 1;
    j_hi = std::min(j_lo + 1, k);
  }
  double best_ks = kInf;
  for (std::size_t j = j_lo; j < j_hi; ++j) {
    if (!std::isfinite(xo.fixed) && (edges[j] < xo.lo || edges[j] > xo.hi)) continue;
    if (tail_count[j] < static_cast<double>(xo.min_tail)) continue;
    const BinnedOne one = fit_tail(make_tail(edges, counts, j), so);
    if (!one.ok) {
      if (best.message.empty()) best.message = "edge " + fmt(edges[j]) + ": " + one.message;
      continue;
    }
    if (one.ks < best_ks) {
      best_ks = one.ks;
      best.ok = true;
      best.j = j;
      best.one = one;
    }
  }
  if (!best.ok && best.message.empty())
    best.message = "no edge has min_tail = " + std::to_string(xo.min_tail) + " counts above it";
  return best;
}

}  // namespace

BinnedPowerLawFit fit_power_law_binned(const Histogram& hist, const PowerLawOptions& options) {
  options.x_min.validate();
  options.bootstrap.validate();
  options.solver.validate("PowerLawOptions");
  const auto& e = hist.edges;
  const auto& h = hist.counts;
  if (e.size() != h.size() + 1 || h.empty())
    throw std::invalid_argument("fit_power_law_binned: " + std::to_string(e.size()) + " edges for " +
                                std::to_string(h.size()) + " counts: need counts + 1 >= 2");
  if (!(e[0] > 0.0) || !std::isfinite(e[0]))
    throw std::invalid_argument("fit_power_law_binned: edges[0] = " + fmt(e[0]) + ": must be finite and > 0");
  for (std::size_t i = 1; i < e.size(); ++i)
    if (!(e[i] > e[i - 1]) || (std::isinf(e[i]) && i + 1 != e.size()))
      throw std::invalid_argument("fit_power_law_binned: edges[" + std::to_string(i) + "] = " + fmt(e[i]) +
                                  ": edges must increase (only the last may be inf)");
  for (std::size_t i = 0; i < h.size(); ++i)
    if (!(h[i] >= 0.0) || !std::isfinite(h[i]))
      throw std::invalid_argument("fit_power_law_binned: counts[" + std::to_string(i) + "] = " + fmt(h[i]) +
                                  ": must be finite and >= 0");

  BinnedPowerLawFit fit;
  const double level = options.bootstrap.level;
  fit.n_total = std::accumulate(h.begin(), h.end(), 0.0);
  const BinnedScan best = scan_binned(e, h, options.x_min, options.solver);
  if (!best.ok) {
    fit.message = best.message;
    return fit;
  }
  const BinnedTail t = make_tail(e, h, best.j);
  const double a = best.one.alpha;
  fit.converged = true;
  fit.iterations = best.one.iterations;
  fit.bin_min = best.j;
  fit.n_bins_tail = h.size() - best.j;
  fit.n_tail = t.n;
  fit.ks = best.one.ks;
  fit.log_likelihood = binned_loglik(t, a);
  fit.x_min.value = e[best.j];
  // Observed Fisher information by a central second difference.
  const double step = 1e-4 * (a - 1.0);
  const double d2 =
      (binned_loglik(t, a + step) - 2.0 * fit.log_likelihood + binned_loglik(t, a - step)) / (step * step);
  fit.alpha_density.value = a;
  fit.alpha_density.sigma = d2 < 0.0 ? 1.0 / std::sqrt(-d2) : kNaN;
  fit.alpha_density.sigma_method = "asymptotic (observed Fisher information) at fixed x_min";

  const BootstrapOptions& bo = options.bootstrap;
  if (bo.replicates > 0) {
    const auto n_draw = static_cast<unsigned>(std::llround(fit.n_total));
    std::vector<double> p(h.begin(), h.end());
    std::vector<double> alpha(bo.replicates, kNaN), xmin(bo.replicates, kNaN);
    XminOptions rxo = options.x_min;
    if (!bo.reselect_x_min) rxo.fixed = e[best.j];
    detail::parallel_for(bo.replicates, bo.threads, [&](std::size_t r, unsigned) {
      auto rng = detail::replicate_rng(bo.seed, r);
      gsl_rng* g = gsl_rng_alloc(gsl_rng_mt19937);
      gsl_rng_set(g, static_cast<unsigned long>(rng()));
      std::vector<unsigned> n(h.size());
      gsl_ran_multinomial(g, h.size(), n_draw, p.data(), n.data());
      gsl_rng_free(g);
      std::vector<double> c(n.begin(), n.end());
      const BinnedScan rs = scan_binned(e, c, rxo, options.solver);
      if (rs.ok) {
        alpha[r] = rs.one.alpha;
        xmin[r] = e[rs.j];
      }
    });
    std::vector<double> ok_x;
    for (std::size_t r = 0; r < bo.replicates; ++r)
      if (std::isfinite(alpha[r])) {
        fit.bootstrap_alpha.push_back(alpha[r]);
        ok_x.push_back(xmin[r]);
      }
    fit.bootstrap_failed = bo.replicates - fit.bootstrap_alpha.size();
    if (fit.bootstrap_alpha.size() >= 2) {
      const std::string method = "bootstrap percentile, " + std::to_string(fit.bootstrap_alpha.size()) +
                                 " multinomial replicates of the histogram" +
                                 (bo.reselect_x_min ? ", x_min re-selected" : ", x_min fixed");
      detail::set_percentile_interval(fit.alpha_density, fit.bootstrap_alpha, level, method);
      detail::set_percentile_interval(fit.x_min, ok_x, level, method);
    }
  }
  if (!fit.alpha_density.has_interval())
    detail::set_normal_interval(fit.alpha_density, level, "asymptotic: value -+ z sigma");
  fit.alpha_survival = fit.alpha_density;
  fit.alpha_survival.value -= 1.0;
  fit.alpha_survival.low -= 1.0;
  fit.alpha_survival.high -= 1.0;
  return fit;
}

std::string BinnedPowerLawFit::report() const {
  std::ostringstream os;
  os << "power law (ML, binned multinomial): " << (converged ? "converged" : "NOT converged: " + message)
     << "\n  alpha_density  = " << format(alpha_density) << "   <- compare with the paper's 2.75"
     << "\n  alpha_survival = " << format(alpha_survival)
     << "   (= alpha_density - 1)\n  window x >= x_min = " << format(x_min) << " (bin " << bin_min << ", "
     << n_bins_tail << " tail bins, " << fmt(n_tail) << " of " << fmt(n_total) << " counts), KS = " << fmt(ks) << "\n";
  return os.str();
}

// ---------------------------------------------------------------------------

OlsPowerLawFit fit_power_law_ols(std::span<const double> values, double x_min, double bins_per_decade, double level) {
  detail::validate_level(level, "fit_power_law_ols: level");
  if (!(x_min > 0.0) || !std::isfinite(x_min))
    throw std::invalid_argument("fit_power_law_ols: x_min = " + fmt(x_min) + ": must be finite and > 0");
  if (!(bins_per_decade > 0.0) || !std::isfinite(bins_per_decade))
    throw std::invalid_argument("fit_power_law_ols: bins_per_decade = " + fmt(bins_per_decade) +
                                ": must be finite and > 0");
  OlsPowerLawFit fit;
  fit.x_min = x_min;
  double x_max = 0.0;
  for (double v : values)
    if (v >= x_min && std::isfinite(v)) x_max = std::max(x_max, v);
  fit.x_max = x_max;
  if (!(x_max > x_min)) {
    fit.message = "fewer than two distinct values above x_min";
    return fit;
  }
  const double dl = std::log(10.0) / bins_per_decade;
  const auto nb = static_cast<std::size_t>(std::floor(std::log(x_max / x_min) / dl)) + 1;
  std::vector<double> count(nb, 0.0);
  for (double v : values)
    if (v >= x_min && std::isfinite(v)) ++count[std::min(nb - 1, static_cast<std::size_t>(std::log(v / x_min) / dl))];
  std::vector<double> X, Y;
  for (std::size_t i = 0; i < nb; ++i) {
    if (count[i] == 0.0) continue;
    const double lo = x_min * std::exp(dl * static_cast<double>(i));
    const double width = lo * std::expm1(dl);
    X.push_back(std::log(lo) + 0.5 * dl);
    Y.push_back(std::log(count[i] / width));
  }
  fit.bins_used = X.size();
  if (X.size() < 3) {
    fit.message = "fewer than three non-empty bins";
    return fit;
  }
  const double n = static_cast<double>(X.size());
  const double mx = std::accumulate(X.begin(), X.end(), 0.0) / n;
  const double my = std::accumulate(Y.begin(), Y.end(), 0.0) / n;
  double sxx = 0.0, sxy = 0.0;
  for (std::size_t i = 0; i < X.size(); ++i) {
    sxx += (X[i] - mx) * (X[i] - mx);
    sxy += (X[i] - mx) * (Y[i] - my);
  }
  const double slope = sxy / sxx;
  double rss = 0.0;
  for (std::size_t i = 0; i < X.size(); ++i) {
    const double r = Y[i] - my - slope * (X[i] - mx);
    rss += r * r;
  }
  fit.alpha_density.value = -slope;
  fit.alpha_density.sigma = std::sqrt(rss / (n - 2.0) / sxx);
  fit.alpha_density.sigma_method = "least-squares regression error (bins treated as independent)";
  detail::set_normal_interval(fit.alpha_density, level, "value -+ z sigma");
  fit.alpha_survival = fit.alpha_density;
  fit.alpha_survival.value -= 1.0;
  fit.alpha_survival.low -= 1.0;
  fit.alpha_survival.high -= 1.0;
  fit.converged = true;
  return fit;
}

}  // namespace granular::fit
