// granular fits — N(tau) = A (1 + tau/tau0)^-alpha by weighted least squares
// on ln N with Poisson weights (Denniston & Li 1999, Fig. 2b and its text).
#include "granular/fit/survival_model.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include <ceres/ceres.h>

#include "detail.hpp"
#include "tail.hpp"

namespace granular::fit {

using detail::fmt;

void SurvivalModelOptions::validate() const {
  const std::string w = "SurvivalModelOptions.";
  if (!(tau_lo >= 0.0) || !(tau_hi > tau_lo))
    throw std::invalid_argument(w + "tau_lo, tau_hi = " + fmt(tau_lo) + ", " + fmt(tau_hi) +
                                ": need 0 <= tau_lo < tau_hi");
  if (!(min_count > 0.0)) throw std::invalid_argument(w + "min_count = " + fmt(min_count) + ": must be > 0");
  detail::validate_level(level, w + "level");
  if (bootstrap_replicates == 1) throw std::invalid_argument(w + "bootstrap_replicates = 1: use 0 (none) or >= 2");
  solver.validate("SurvivalModelOptions");
}

namespace {

void check_tau(std::span<const double> tau, const std::string& where) {
  for (std::size_t j = 0; j < tau.size(); ++j)
    if (!(tau[j] > 0.0) || !std::isfinite(tau[j]) || (j && !(tau[j] > tau[j - 1])))
      throw std::invalid_argument(where + ": tau[" + std::to_string(j) + "] = " + fmt(tau[j]) +
                                  ": tau must be finite, > 0 and increasing");
}

// N(tau_j) from the sorted samples with multiplicities w (nullptr: ones).
std::vector<double> curve_at(const detail::Sorted& s, const std::uint32_t* w, const std::vector<double>& surv,
                             const std::vector<std::size_t>& pos) {
  double total = 0.0;
  if (w) {
    for (std::size_t j = 0; j < s.size(); ++j) total += w[j];
  } else {
    total = static_cast<double>(s.size());
  }
  std::vector<double> n(pos.size());
  for (std::size_t k = 0; k < pos.size(); ++k) n[k] = total * surv[pos[k]];
  return n;
}

struct Residual {
  double tau, log_n, weight;
  template <class T>
  bool operator()(const T* p, T* r) const {
    using std::exp;
    using std::log1p;
    // p = (ln A, ln tau0, alpha)
    r[0] = weight * (log_n - p[0] + p[2] * log1p(tau * exp(-p[1])));
    return true;
  }
};

struct Solved {
  bool ok = false;
  std::array<double, 3> p{};
  double chi2 = kNaN;
  int iterations = 0;
  std::string message;
  double cov[9] = {};
  bool have_cov = false;
};

Solved solve(const std::vector<double>& tau, const std::vector<double>& n, const SolverOptions& so,
             bool want_covariance) {
  Solved s;
  const std::size_t m = tau.size();
  // Seeds: A from the first point, alpha from the last half's log-log slope,
  // tau0 where the model with those would have fallen by 2^alpha.
  const std::size_t h = m / 2;
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (std::size_t j = h; j < m; ++j) {
    const double x = std::log(tau[j]), y = std::log(n[j]);
    sx += x;
    sy += y;
    sxx += x * x;
    sxy += x * y;
  }
  const double k = static_cast<double>(m - h);
  double alpha0 = -(k * sxy - sx * sy) / (k * sxx - sx * sx);
  if (!(alpha0 > 0.1) || !std::isfinite(alpha0)) alpha0 = 2.0;
  const double log_a0 = std::log(n[0]);
  const double log_target = log_a0 - alpha0 * std::log(2.0);
  double tau0 = tau[0];
  for (std::size_t j = 0; j < m; ++j)
    if (std::log(n[j]) >= log_target) tau0 = tau[j];
  s.p = {log_a0, std::log(tau0), alpha0};

  ceres::Problem problem;
  for (std::size_t j = 0; j < m; ++j)
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<Residual, 1, 3>(new Residual{tau[j], std::log(n[j]), std::sqrt(n[j])}), nullptr,
        s.p.data());
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::DENSE_QR;
  o.function_tolerance = so.function_tolerance;
  o.gradient_tolerance = so.gradient_tolerance;
  o.parameter_tolerance = so.parameter_tolerance;
  o.max_num_iterations = so.max_iterations;
  o.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(o, &problem, &summary);
  s.iterations = static_cast<int>(summary.iterations.size());
  s.chi2 = 2.0 * summary.final_cost;
  s.ok = summary.termination_type == ceres::CONVERGENCE && std::isfinite(s.chi2);
  if (!s.ok) s.message = "Ceres: " + summary.message;
  if (s.ok && want_covariance) {
    ceres::Covariance::Options co;
    co.algorithm_type = ceres::DENSE_SVD;
    ceres::Covariance cov(co);
    std::vector<std::pair<const double*, const double*>> blocks = {{s.p.data(), s.p.data()}};
    if (cov.Compute(blocks, &problem)) s.have_cov = cov.GetCovarianceBlock(s.p.data(), s.p.data(), s.cov);
  }
  return s;
}

SurvivalModelFit fit_curve(const SurvivalCurve& curve, const SurvivalModelOptions& opt, std::vector<double>* tau_used,
                           std::vector<std::size_t>* index_used) {
  SurvivalModelFit fit;
  std::vector<double> tau, n;
  for (std::size_t j = 0; j < curve.tau.size(); ++j) {
    const double t = curve.tau[j], c = curve.n_surviving[j];
    if (t < opt.tau_lo || t > opt.tau_hi || !(c >= opt.min_count)) continue;
    tau.push_back(t);
    n.push_back(c);
    if (index_used) index_used->push_back(j);
  }
  fit.points = tau.size();
  if (tau.size() < 5) {
    fit.message = "fewer than 5 points with N >= min_count = " + fmt(opt.min_count) + " in [" + fmt(opt.tau_lo) + ", " +
                  fmt(opt.tau_hi) + "]";
    return fit;
  }
  fit.tau_lo = tau.front();
  fit.tau_hi = tau.back();
  const Solved s = solve(tau, n, opt.solver, true);
  fit.iterations = s.iterations;
  fit.chi2 = s.chi2;
  fit.ndf = static_cast<int>(tau.size()) - 3;
  if (!s.ok) {
    fit.message = s.message;
    return fit;
  }
  fit.converged = true;
  const std::string method = "ceres::Covariance (points treated as independent: too narrow)";
  auto set = [&](Estimate& e, double value, double sigma, bool log_param) {
    e.value = log_param ? std::exp(value) : value;
    e.level = opt.level;
    e.sigma_method = method;
    e.interval_method = log_param ? "exp(ln value -+ z sigma_ln)" : "value -+ z sigma";
    if (!s.have_cov) return;
    const double z = two_sided_z(opt.level);
    e.sigma = log_param ? e.value * sigma : sigma;
    e.low = log_param ? std::exp(value - z * sigma) : value - z * sigma;
    e.high = log_param ? std::exp(value + z * sigma) : value + z * sigma;
  };
  set(fit.amplitude, s.p[0], std::sqrt(s.cov[0]), true);
  set(fit.tau0, s.p[1], std::sqrt(s.cov[4]), true);
  set(fit.alpha_survival, s.p[2], std::sqrt(s.cov[8]), false);
  if (!s.have_cov) fit.message = "covariance unavailable (rank-deficient Jacobian): no interval";
  if (tau_used) *tau_used = tau;
  return fit;
}

void finish_density(SurvivalModelFit& fit) {
  fit.alpha_density = fit.alpha_survival;
  fit.alpha_density.value += 1.0;
  fit.alpha_density.low += 1.0;
  fit.alpha_density.high += 1.0;
}

}  // namespace

SurvivalCurve survival_curve(const Samples& samples, std::span<const double> tau) {
  check_tau(tau, "survival_curve");
  const detail::Sorted s = detail::sort_samples(samples, "survival_curve");
  std::vector<double> surv;
  detail::survival_before(s, nullptr, surv);
  std::vector<std::size_t> pos;
  for (double t : tau)
    pos.push_back(static_cast<std::size_t>(std::upper_bound(s.x.begin(), s.x.end(), t) - s.x.begin()));
  SurvivalCurve c;
  c.tau.assign(tau.begin(), tau.end());
  c.n_surviving = curve_at(s, nullptr, surv, pos);
  return c;
}

SurvivalCurve survival_curve(const Histogram& h) {
  if (h.edges.size() != h.counts.size() + 1)
    throw std::invalid_argument("survival_curve: " + std::to_string(h.edges.size()) + " edges for " +
                                std::to_string(h.counts.size()) + " counts");
  SurvivalCurve c;
  double above = std::accumulate(h.counts.begin(), h.counts.end(), 0.0);
  for (std::size_t i = 0; i < h.counts.size(); ++i) {
    c.tau.push_back(h.edges[i]);
    c.n_surviving.push_back(above);
    above -= h.counts[i];
  }
  check_tau(c.tau, "survival_curve(histogram)");
  return c;
}

SurvivalModelFit fit_survival_model(const SurvivalCurve& curve, const SurvivalModelOptions& options) {
  options.validate();
  if (curve.tau.size() != curve.n_surviving.size())
    throw std::invalid_argument("fit_survival_model: " + std::to_string(curve.tau.size()) + " tau for " +
                                std::to_string(curve.n_surviving.size()) + " counts");
  check_tau(curve.tau, "fit_survival_model");
  SurvivalModelFit fit = fit_curve(curve, options, nullptr, nullptr);
  finish_density(fit);
  return fit;
}

SurvivalModelFit fit_survival_model(const Samples& samples, std::span<const double> tau,
                                    const SurvivalModelOptions& options) {
  options.validate();
  check_tau(tau, "fit_survival_model");
  const detail::Sorted s = detail::sort_samples(samples, "fit_survival_model");
  std::vector<std::size_t> pos;
  for (double t : tau)
    pos.push_back(static_cast<std::size_t>(std::upper_bound(s.x.begin(), s.x.end(), t) - s.x.begin()));
  std::vector<double> surv;
  detail::survival_before(s, nullptr, surv);
  SurvivalCurve curve;
  curve.tau.assign(tau.begin(), tau.end());
  curve.n_surviving = curve_at(s, nullptr, surv, pos);
  std::vector<double> tau_used;
  std::vector<std::size_t> index_used;
  SurvivalModelFit fit = fit_curve(curve, options, &tau_used, &index_used);
  if (fit.converged && options.bootstrap_replicates > 0) {
    // Replicates refit the same tau window (the points kept by the data fit).
    std::vector<std::size_t> pos_used;
    for (std::size_t j : index_used) pos_used.push_back(pos[j]);
    std::vector<double> alpha(options.bootstrap_replicates, kNaN);
    const unsigned threads = detail::thread_count(0, options.bootstrap_replicates);
    std::vector<detail::Workspace> ws(threads);
    detail::parallel_for(options.bootstrap_replicates, threads, [&](std::size_t r, unsigned worker) {
      detail::Workspace& w = ws[worker];
      auto rng = detail::replicate_rng(options.seed, r);
      detail::draw_group_weights(s, rng, w);
      detail::survival_before(s, w.w.data(), w.surv);
      const std::vector<double> n = curve_at(s, w.w.data(), w.surv, pos_used);
      std::vector<double> t2, n2;
      for (std::size_t k = 0; k < n.size(); ++k)
        if (n[k] > 0.0) {
          t2.push_back(tau_used[k]);
          n2.push_back(n[k]);
        }
      if (t2.size() < 5) return;
      const Solved sr = solve(t2, n2, options.solver, false);
      if (sr.ok) alpha[r] = sr.p[2];
    });
    for (double a : alpha)
      if (std::isfinite(a)) fit.bootstrap_alpha.push_back(a);
    if (fit.bootstrap_alpha.size() >= 2) {
      detail::set_percentile_interval(
          fit.alpha_survival, fit.bootstrap_alpha, options.level,
          "bootstrap percentile, " + std::to_string(fit.bootstrap_alpha.size()) + " replicates over " +
              (samples.groups.empty() ? std::string("samples") : std::to_string(s.n_groups) + " groups"));
      fit.alpha_survival.sigma = detail::sample_sd(fit.bootstrap_alpha);
      fit.alpha_survival.sigma_method = "bootstrap standard deviation";
    }
  }
  finish_density(fit);
  return fit;
}

std::string SurvivalModelFit::report() const {
  std::ostringstream os;
  os << "survival model N = A (1 + tau/tau0)^-alpha (weighted LS): "
     << (converged ? "converged" : "NOT converged: " + message) << "\n  alpha_density  = " << format(alpha_density)
     << "   <- compare with the paper's 2.75 (density A alpha/tau0 (1 + tau/tau0)^-(alpha+1))"
     << "\n  alpha_survival = " << format(alpha_survival) << "   (the model's alpha)\n  tau0 = " << format(tau0)
     << ", A = " << format(amplitude) << "\n  window tau in [" << fmt(tau_lo) << ", " << fmt(tau_hi) << "], " << points
     << " points, chi2/ndf = " << fmt(chi2) << "/" << ndf << ", interval: " << alpha_survival.interval_method << "\n";
  return os.str();
}

}  // namespace granular::fit
