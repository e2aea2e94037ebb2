// granular fits — continuous power law by maximum likelihood (Clauset,
// Shalizi & Newman, SIAM Rev. 51, 661 (2009), Sec. 3), with right-censoring,
// a group bootstrap and the semi-parametric goodness-of-fit test.
//
// Censored likelihood above x_min, a = alpha_density:
//   l(a) = sum_obs [ln(a-1) - ln x_min - a ln(x/x_min)] - (a-1) sum_cens ln(c/x_min)
// so dl/da = 0 gives a - 1 = n_obs / (sum_obs ln(x/x_min) + sum_cens ln(c/x_min)):
// censoring keeps the closed form (it is that of an exponential in ln x with
// censoring). The scan and the bootstrap replicates use it; the reported
// estimate is Ceres' minimum of the mean negative log-likelihood in
// u = ln(a - 1), seeded by it (the two agree to the solver tolerance, which
// the tests check). Fisher information: -d2l/da2 = n_obs / (a-1)^2.
#include "granular/fit/powerlaw.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "detail.hpp"
#include "minimise.hpp"
#include "tail.hpp"

namespace granular::fit {

using detail::fmt;

void XminOptions::validate() const {
  const std::string w = "PowerLawOptions.x_min.";
  if (!std::isnan(fixed) && !(fixed > 0.0 && std::isfinite(fixed)))
    throw std::invalid_argument(w + "fixed = " + fmt(fixed) + ": must be NaN (scan) or finite and > 0");
  if (!(lo >= 0.0) || !(hi > lo))
    throw std::invalid_argument(w + "lo, hi = " + fmt(lo) + ", " + fmt(hi) + ": need 0 <= lo < hi");
  if (max_candidates < 2)
    throw std::invalid_argument(w + "max_candidates = " + std::to_string(max_candidates) + ": must be >= 2");
  if (min_tail < 2) throw std::invalid_argument(w + "min_tail = " + std::to_string(min_tail) + ": must be >= 2");
}

void BootstrapOptions::validate() const {
  detail::validate_level(level, "PowerLawOptions.bootstrap.level");
  if (replicates == 1) throw std::invalid_argument("PowerLawOptions.bootstrap.replicates = 1: use 0 (none) or >= 2");
}

void GofOptions::validate() const {
  if (replicates < 2)
    throw std::invalid_argument("GofOptions.replicates = " + std::to_string(replicates) + ": must be >= 2");
}

namespace {

// Mean negative censored log-likelihood of the power law in u = ln(a - 1).
struct PowerLawNll {
  double n_obs, sum_obs, sum_cens, log_x_min, n_tail;
  template <class T>
  bool operator()(const T* u, T* cost) const {
    using std::exp;
    const T b = exp(u[0]);  // a - 1
    *cost = -(n_obs * (u[0] - log_x_min) - (b + 1.0) * sum_obs - b * sum_cens) / n_tail;
    return true;
  }
};

double power_law_loglik(double a, const detail::Tail& t) {
  return t.w_obs * (std::log(a - 1.0) - std::log(t.x_min)) - a * t.sum_obs - (a - 1.0) * t.sum_cens;
}

std::string group_phrase(const detail::Sorted& s, bool grouped) {
  return grouped ? "over " + std::to_string(s.n_groups) + " groups" : "over samples";
}

}  // namespace

PowerLawFit fit_power_law(std::span<const double> values, const PowerLawOptions& options) {
  return fit_power_law(Samples{values, {}, {}}, options);
}

PowerLawFit fit_power_law(const Samples& samples, const PowerLawOptions& options) {
  options.x_min.validate();
  options.bootstrap.validate();
  options.solver.validate("PowerLawOptions");
  const detail::Sorted s = detail::sort_samples(samples, "fit_power_law");
  const bool grouped = !samples.groups.empty();
  const XminOptions& xo = options.x_min;
  const double level = options.bootstrap.level;

  PowerLawFit fit;
  fit.n_total = s.size();
  fit.n_groups = s.n_groups;
  if (s.size() == 0) {
    fit.message = "no samples";
    return fit;
  }

  const std::vector<std::size_t> starts = detail::candidate_starts(s, xo);
  fit.n_candidates = starts.size();
  std::vector<double> surv;
  detail::survival_before(s, nullptr, surv);
  const detail::ScanResult best = detail::scan(s, nullptr, surv, starts, xo);
  if (!best.ok) {
    fit.message = best.message;
    return fit;
  }
  const detail::Tail& t = best.tail;
  fit.alpha_closed_form = best.alpha;
  fit.n_tail = s.size() - t.start;
  fit.n_tail_censored = 0;
  for (std::size_t j = t.start; j < s.size(); ++j) fit.n_tail_censored += s.cens[j];

  // Ceres refinement from the closed form.
  const PowerLawNll nll{t.w_obs, t.sum_obs, t.sum_cens, std::log(t.x_min), t.w_obs + t.w_cens};
  const auto m = detail::minimise_autodiff<1>(nll, {std::log(best.alpha - 1.0)}, options.solver);
  fit.iterations = m.iterations;
  const double a = 1.0 + std::exp(m.x[0]);
  fit.converged = m.converged;
  if (!m.converged) fit.message = m.message;

  fit.alpha_density.value = a;
  fit.alpha_density.sigma = (a - 1.0) / std::sqrt(t.w_obs);
  fit.alpha_density.sigma_method = "asymptotic (a - 1)/sqrt(n_observed) at fixed x_min";
  fit.x_min.value = t.x_min;
  fit.ks = detail::ks_distance(s, surv, t.start, std::log(t.x_min), a, xo.ks_max_points);
  fit.log_likelihood = power_law_loglik(a, t);

  // Bootstrap: groups resampled with replacement, x_min re-selected.
  const BootstrapOptions& bo = options.bootstrap;
  if (bo.replicates > 0) {
    std::vector<double> alpha(bo.replicates, kNaN), xmin(bo.replicates, kNaN);
    const std::size_t fixed_start[1] = {t.start};
    XminOptions rxo = xo;
    if (!bo.reselect_x_min) rxo.fixed = t.x_min;
    const std::span<const std::size_t> rstarts =
        bo.reselect_x_min ? std::span<const std::size_t>(starts) : std::span<const std::size_t>(fixed_start);
    const unsigned threads = detail::thread_count(bo.threads, bo.replicates);
    std::vector<detail::Workspace> ws(threads);
    detail::parallel_for(bo.replicates, threads, [&](std::size_t r, unsigned worker) {
      detail::Workspace& w = ws[worker];
      auto rng = detail::replicate_rng(bo.seed, r);
      detail::draw_group_weights(s, rng, w);
      detail::survival_before(s, w.w.data(), w.surv);
      const detail::ScanResult rr = detail::scan(s, w.w.data(), w.surv, rstarts, rxo);
      if (rr.ok) {
        alpha[r] = rr.alpha;
        xmin[r] = rr.tail.x_min;
      }
    });
    for (std::size_t r = 0; r < bo.replicates; ++r)
      if (std::isfinite(alpha[r])) {
        fit.bootstrap_alpha.push_back(alpha[r]);
        fit.bootstrap_x_min.push_back(xmin[r]);
      }
    fit.bootstrap_failed = bo.replicates - fit.bootstrap_alpha.size();
  }
  if (fit.bootstrap_alpha.size() >= 2) {
    const std::string method = "bootstrap percentile, " + std::to_string(fit.bootstrap_alpha.size()) + " replicates " +
                               group_phrase(s, grouped) + (bo.reselect_x_min ? ", x_min re-selected" : ", x_min fixed");
    detail::set_percentile_interval(fit.alpha_density, fit.bootstrap_alpha, level, method);
    detail::set_percentile_interval(fit.x_min, fit.bootstrap_x_min, level, method);
    fit.x_min.sigma = detail::sample_sd(fit.bootstrap_x_min);
    fit.x_min.sigma_method = "bootstrap standard deviation";
  } else {
    detail::set_normal_interval(fit.alpha_density, level, "asymptotic: value -+ z sigma");
  }
  fit.alpha_survival = fit.alpha_density;
  fit.alpha_survival.value -= 1.0;
  fit.alpha_survival.low -= 1.0;
  fit.alpha_survival.high -= 1.0;
  return fit;
}

std::string PowerLawFit::report() const {
  std::ostringstream os;
  os << "power law (ML, continuous" << (n_tail_censored ? ", censored" : "")
     << "): " << (converged ? "converged" : "NOT converged: " + message) << "\n"
     << "  alpha_density  = " << format(alpha_density) << "   <- compare with the paper's 2.75\n"
     << "  alpha_survival = " << format(alpha_survival) << "   (= alpha_density - 1)\n"
     << "  window x >= x_min = " << format(x_min) << "; " << n_tail << " of " << n_total << " samples in the tail ("
     << n_tail_censored << " censored), " << n_candidates << " candidates\n"
     << "  KS = " << fmt(ks) << ", log L = " << fmt(log_likelihood, 10)
     << ", interval: " << alpha_density.interval_method << "\n";
  return os.str();
}

// ---------------------------------------------------------------------------

GofResult power_law_gof(const Samples& samples, const PowerLawFit& fit, const PowerLawOptions& options,
                        const GofOptions& gof) {
  options.x_min.validate();
  gof.validate();
  GofResult g;
  if (!fit.converged || !std::isfinite(fit.alpha_density.value)) {
    g.message = "the power-law fit did not converge: " + fit.message;
    return g;
  }
  const detail::Sorted s = detail::sort_samples(samples, "power_law_gof");
  const double a = fit.alpha_density.value, x_min = fit.x_min.value;
  g.ks = fit.ks;
  const std::size_t n = s.size();
  const auto start = static_cast<std::size_t>(std::lower_bound(s.x.begin(), s.x.end(), x_min) - s.x.begin());
  const std::size_t n_tail = n - start;
  std::vector<double> cens_tail;
  for (std::size_t j = start; j < n; ++j)
    if (s.cens[j]) cens_tail.push_back(s.x[j]);
  const double p_tail = static_cast<double>(n_tail) / static_cast<double>(n);
  const double p_cens = n_tail ? static_cast<double>(cens_tail.size()) / static_cast<double>(n_tail) : 0.0;

  std::vector<double> ks(gof.replicates, kNaN);
  detail::parallel_for(gof.replicates, gof.threads, [&](std::size_t r, unsigned) {
    auto rng = detail::replicate_rng(gof.seed, r);
    std::vector<double> v(n);
    std::vector<std::uint8_t> c(n, 0);
    for (std::size_t i = 0; i < n; ++i) {
      if (start == 0 || detail::uniform_open(rng) < p_tail) {
        v[i] = x_min * std::pow(detail::uniform_open(rng), -1.0 / (a - 1.0));
        if (!cens_tail.empty() && detail::uniform_open(rng) < p_cens) {
          const double cc = cens_tail[detail::bounded(rng, cens_tail.size())];
          if (v[i] > cc) {
            v[i] = cc;
            c[i] = 1;
          }
        }
      } else {
        const std::size_t k = detail::bounded(rng, start);
        v[i] = s.x[k];
        c[i] = s.cens[k];
      }
    }
    const detail::Sorted rs = detail::sort_samples(Samples{v, c, {}}, "power_law_gof");
    const auto rstarts = detail::candidate_starts(rs, options.x_min);
    std::vector<double> surv;
    detail::survival_before(rs, nullptr, surv);
    const detail::ScanResult rr = detail::scan(rs, nullptr, surv, rstarts, options.x_min);
    if (rr.ok) ks[r] = rr.ks;
  });
  std::size_t exceed = 0;
  for (double k : ks) {
    if (!std::isfinite(k)) {
      ++g.failed;
      continue;
    }
    ++g.replicates;
    if (k >= g.ks) ++exceed;
  }
  if (g.replicates == 0) {
    g.message = "no synthetic data set could be fitted";
    return g;
  }
  g.p_value = static_cast<double>(exceed) / static_cast<double>(g.replicates);
  g.p_sigma = std::sqrt(g.p_value * (1.0 - g.p_value) / static_cast<double>(g.replicates));
  g.converged = true;
  return g;
}

std::vector<double> log_edges(double lo, double hi, std::size_t n) {
  if (!(lo > 0.0) || !(hi > lo) || !std::isfinite(hi) || n == 0)
    throw std::invalid_argument("log_edges(" + fmt(lo) + ", " + fmt(hi) + ", " + std::to_string(n) +
                                "): need 0 < lo < hi < inf and n >= 1");
  std::vector<double> e(n + 1);
  const double r = std::log(hi / lo);
  for (std::size_t i = 0; i <= n; ++i) e[i] = lo * std::exp(r * static_cast<double>(i) / static_cast<double>(n));
  e.front() = lo;
  e.back() = hi;
  return e;
}

}  // namespace granular::fit
