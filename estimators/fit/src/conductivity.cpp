// granular fits — kappa from Q_x = -kappa dT/dx with errors in both
// variables, and the cell-by-cell test of kappa = rho f_c (Denniston & Li
// 1999, Fig. 3d).
#include "granular/fit/conductivity.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include <ceres/ceres.h>
#include <gsl/gsl_cdf.h>

#include "detail.hpp"

namespace granular::fit {

using detail::fmt;

const char* name(CellVerdict v) {
  switch (v) {
    case CellVerdict::holds:
      return "holds";
    case CellVerdict::fails:
      return "fails";
    case CellVerdict::unresolved:
      return "unresolved";
    case CellVerdict::no_comparison:
      return "no comparison";
    case CellVerdict::outside_window:
      return "outside window";
  }
  return "?";
}

void ConductivityOptions::validate() const {
  const std::string w = "ConductivityOptions.";
  if (!(x_hi > x_lo))
    throw std::invalid_argument(w + "x_lo, x_hi = " + fmt(x_lo) + ", " + fmt(x_hi) + ": need x_lo < x_hi");
  detail::validate_level(level, w + "level");
  if (bootstrap_replicates == 1) throw std::invalid_argument(w + "bootstrap_replicates = 1: use 0 (none) or >= 2");
  if (!(z_hold > 0.0)) throw std::invalid_argument(w + "z_hold = " + fmt(z_hold) + ": must be > 0");
  if (!(min_gradient_sigma >= 0.0))
    throw std::invalid_argument(w + "min_gradient_sigma = " + fmt(min_gradient_sigma) + ": must be >= 0");
  solver.validate("ConductivityOptions");
}

namespace {

// Residuals of cell i: (y_i + s u*_i)/sy_i and (u_i - u*_i)/su_i.
struct FluxResidual {
  double y, sy;
  template <class T>
  bool operator()(const T* s, const T* u_true, T* r) const {
    r[0] = (y + s[0] * u_true[0]) / sy;
    return true;
  }
};
struct RegressorResidual {
  double u, su;
  template <class T>
  bool operator()(const T* u_true, T* r) const {
    r[0] = (u - u_true[0]) / su;
    return true;
  }
};

struct Solution {
  bool ok = false;
  double slope = kNaN, sigma = kNaN, chi2 = kNaN;
  int iterations = 0;
  std::string message;
};

Solution solve(const std::vector<double>& y, const std::vector<double>& sy, const std::vector<double>& u,
               const std::vector<double>& su, const SolverOptions& so, bool want_sigma) {
  Solution out;
  const std::size_t n = y.size();
  // Seed: weighted least squares ignoring the regressor errors.
  double num = 0.0, den = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    num -= y[i] * u[i] / (sy[i] * sy[i]);
    den += u[i] * u[i] / (sy[i] * sy[i]);
  }
  if (!(den > 0.0)) {
    out.message = "every regressor is zero: the slope is undetermined";
    return out;
  }
  double slope = num / den;
  std::vector<double> u_true(u);
  ceres::Problem problem;
  for (std::size_t i = 0; i < n; ++i) {
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<FluxResidual, 1, 1, 1>(new FluxResidual{y[i], sy[i]}),
                             nullptr, &slope, &u_true[i]);
    if (su[i] > 0.0)
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<RegressorResidual, 1, 1>(new RegressorResidual{u[i], su[i]}), nullptr,
          &u_true[i]);
    else
      problem.SetParameterBlockConstant(&u_true[i]);
  }
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::DENSE_SCHUR;  // the latent u* are eliminated: a 1x1 system
  o.function_tolerance = so.function_tolerance;
  o.gradient_tolerance = so.gradient_tolerance;
  o.parameter_tolerance = so.parameter_tolerance;
  o.max_num_iterations = so.max_iterations;
  o.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(o, &problem, &summary);
  out.iterations = static_cast<int>(summary.iterations.size());
  out.chi2 = 2.0 * summary.final_cost;
  out.slope = slope;
  out.ok = summary.termination_type == ceres::CONVERGENCE && std::isfinite(slope);
  if (!out.ok) {
    out.message = "Ceres: " + summary.message;
    return out;
  }
  if (want_sigma) {
    ceres::Covariance::Options co;
    co.algorithm_type = ceres::DENSE_SVD;
    ceres::Covariance cov(co);
    std::vector<std::pair<const double*, const double*>> blocks = {{&slope, &slope}};
    double c = kNaN;
    if (cov.Compute(blocks, &problem) && cov.GetCovarianceBlock(&slope, &slope, &c)) out.sigma = std::sqrt(c);
  }
  return out;
}

ProportionalFit fit_prop(const std::vector<double>& y, const std::vector<double>& sy, const std::vector<double>& u,
                         const std::vector<double>& su, const ConductivityOptions& opt) {
  ProportionalFit f;
  f.cells = y.size();
  if (y.size() < 2) {
    f.message = "fewer than two cells in the window";
    return f;
  }
  const Solution s = solve(y, sy, u, su, opt.solver, true);
  f.iterations = s.iterations;
  f.chi2 = s.chi2;
  f.ndf = static_cast<int>(y.size()) - 1;
  if (!s.ok) {
    f.message = s.message;
    return f;
  }
  f.converged = true;
  f.p_value = gsl_cdf_chisq_Q(f.chi2, f.ndf);
  f.slope.value = s.slope;
  f.slope.sigma = s.sigma;
  f.slope.sigma_method = "ceres::Covariance of the errors-in-variables problem";
  if (std::isfinite(s.sigma)) {
    detail::set_normal_interval(f.slope, opt.level, "value -+ z sigma");
  } else {
    f.message = "covariance unavailable: no interval";
  }
  if (opt.bootstrap_replicates > 0) {
    std::vector<double> reps;
    for (std::size_t r = 0; r < opt.bootstrap_replicates; ++r) {
      auto rng = detail::replicate_rng(opt.seed, r);
      std::vector<double> by, bsy, bu, bsu;
      for (std::size_t k = 0; k < y.size(); ++k) {
        const std::size_t i = detail::bounded(rng, y.size());
        by.push_back(y[i]);
        bsy.push_back(sy[i]);
        bu.push_back(u[i]);
        bsu.push_back(su[i]);
      }
      const Solution b = solve(by, bsy, bu, bsu, opt.solver, false);
      if (b.ok) reps.push_back(b.slope);
    }
    f.slope_bootstrap.value = s.slope;
    if (reps.size() >= 2) {
      f.slope_bootstrap.sigma = detail::sample_sd(reps);
      f.slope_bootstrap.sigma_method = "bootstrap standard deviation";
      detail::set_percentile_interval(
          f.slope_bootstrap, reps, opt.level,
          "bootstrap percentile, " + std::to_string(reps.size()) + " replicates over cells");
    }
  }
  return f;
}

void check_errors(std::span<const double> sy, std::span<const double> su, const std::string& where) {
  for (std::size_t i = 0; i < sy.size(); ++i)
    if (!(sy[i] > 0.0) || !std::isfinite(sy[i]))
      throw std::invalid_argument(where + ": error of the flux [" + std::to_string(i) + "] = " + fmt(sy[i]) +
                                  ": must be finite and > 0");
  for (std::size_t i = 0; i < su.size(); ++i)
    if (!(su[i] >= 0.0) || !std::isfinite(su[i]))
      throw std::invalid_argument(where + ": error of the regressor [" + std::to_string(i) + "] = " + fmt(su[i]) +
                                  ": must be finite and >= 0");
}

}  // namespace

ProportionalFit fit_proportional(std::span<const double> y, std::span<const double> sy, std::span<const double> u,
                                 std::span<const double> su, const ConductivityOptions& options) {
  options.validate();
  if (sy.size() != y.size() || u.size() != y.size() || su.size() != y.size())
    throw std::invalid_argument("fit_proportional: y, sy, u, su must have equal lengths");
  check_errors(sy, su, "fit_proportional");
  for (std::size_t i = 0; i < y.size(); ++i)
    if (!std::isfinite(y[i]) || !std::isfinite(u[i]))
      throw std::invalid_argument("fit_proportional: y or u [" + std::to_string(i) + "] is not finite");
  return fit_prop({y.begin(), y.end()}, {sy.begin(), sy.end()}, {u.begin(), u.end()}, {su.begin(), su.end()}, options);
}

ConductivityFit fit_conductivity(std::span<const ConductivityCell> cells, const ConductivityOptions& options) {
  options.validate();
  for (std::size_t i = 0; i < cells.size(); ++i) {
    const auto& c = cells[i];
    const std::string where = "fit_conductivity: cells[" + std::to_string(i) + "]";
    if (!std::isfinite(c.x) || !std::isfinite(c.q) || !std::isfinite(c.grad_t))
      throw std::invalid_argument(where + ": x, q and grad_t must be finite");
    if (!(c.q_err > 0.0) || !std::isfinite(c.q_err))
      throw std::invalid_argument(where + ".q_err = " + fmt(c.q_err) + ": must be finite and > 0");
    if (!(c.grad_t_err >= 0.0) || !std::isfinite(c.grad_t_err))
      throw std::invalid_argument(where + ".grad_t_err = " + fmt(c.grad_t_err) + ": must be finite and >= 0");
    if (!std::isnan(c.rho_fc) && (!std::isfinite(c.rho_fc) || !(c.rho_fc_err >= 0.0)))
      throw std::invalid_argument(where + ": rho_fc must be NaN or finite with rho_fc_err >= 0");
  }
  ConductivityFit fit;
  std::vector<double> y, sy, u, su, yr, syr, ur, sur;
  fit.x_lo = kInf;
  fit.x_hi = -kInf;
  for (const auto& c : cells) {
    CellComparison cc;
    cc.x = c.x;
    const bool in = c.x >= options.x_lo && c.x <= options.x_hi;
    if (c.grad_t != 0.0) {
      cc.kappa = -c.q / c.grad_t;
      cc.kappa_err = std::hypot(c.q_err / c.grad_t, c.q * c.grad_t_err / (c.grad_t * c.grad_t));
    }
    cc.rho_fc = c.rho_fc;
    cc.rho_fc_err = c.rho_fc_err;
    if (!in) {
      cc.verdict = CellVerdict::outside_window;
    } else {
      fit.x_lo = std::min(fit.x_lo, c.x);
      fit.x_hi = std::max(fit.x_hi, c.x);
      y.push_back(c.q);
      sy.push_back(c.q_err);
      u.push_back(c.grad_t);
      su.push_back(c.grad_t_err);
      if (std::isfinite(c.rho_fc)) {
        const double s_u = std::hypot(c.rho_fc * c.grad_t_err, c.grad_t * c.rho_fc_err);
        yr.push_back(c.q);
        syr.push_back(c.q_err);
        ur.push_back(c.rho_fc * c.grad_t);
        sur.push_back(s_u);
        if (c.rho_fc != 0.0 && std::isfinite(cc.kappa)) {
          cc.ratio = cc.kappa / c.rho_fc;
          cc.ratio_err = std::abs(cc.ratio) * std::hypot(cc.kappa_err / cc.kappa, c.rho_fc_err / c.rho_fc);
        }
        cc.z = (c.q + c.rho_fc * c.grad_t) / std::sqrt(c.q_err * c.q_err + s_u * s_u);
        if (std::abs(c.grad_t) < options.min_gradient_sigma * c.grad_t_err)
          cc.verdict = CellVerdict::unresolved;
        else
          cc.verdict = std::abs(cc.z) <= options.z_hold ? CellVerdict::holds : CellVerdict::fails;
      }
    }
    fit.cells.push_back(cc);
  }
  fit.kappa = fit_prop(y, sy, u, su, options);
  fit.converged = fit.kappa.converged;
  fit.message = fit.kappa.message;
  if (yr.size() >= 2) {
    fit.ratio = fit_prop(yr, syr, ur, sur, options);
  } else {
    fit.ratio.message = "fewer than two cells with rho_fc in the window";
  }

  // Runs of equal verdicts in x order, and the summary.
  std::vector<std::size_t> order(fit.cells.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return fit.cells[a].x < fit.cells[b].x; });
  for (std::size_t i : order) {
    const auto& c = fit.cells[i];
    if (c.verdict == CellVerdict::holds) ++fit.cells_hold;
    if (c.verdict == CellVerdict::fails) ++fit.cells_fail;
    if (c.verdict == CellVerdict::unresolved) ++fit.cells_unresolved;
    if (!fit.ranges.empty() && fit.ranges.back().verdict == c.verdict) {
      fit.ranges.back().x_last = c.x;
      ++fit.ranges.back().cells;
    } else {
      fit.ranges.push_back({c.x, c.x, 1, c.verdict});
    }
  }
  std::ostringstream os;
  const std::size_t tested = fit.cells_hold + fit.cells_fail;
  os << "Q = -rho f_c dT/dx holds within " << fmt(options.z_hold) << " sigma in " << fit.cells_hold << " of " << tested
     << " tested cells";
  if (fit.cells_unresolved)
    os << " (" << fit.cells_unresolved << " more unresolved: |dT/dx| < " << fmt(options.min_gradient_sigma)
       << " sigma)";
  os << ".";
  for (CellVerdict v : {CellVerdict::holds, CellVerdict::fails, CellVerdict::unresolved}) {
    bool first = true;
    for (const auto& r : fit.ranges) {
      if (r.verdict != v) continue;
      os << (first ? std::string(" ") + name(v) + " at x in " : ", ") << "[" << fmt(r.x_first) << ", " << fmt(r.x_last)
         << "]";
      first = false;
    }
    if (!first) os << ";";
  }
  fit.summary = os.str();
  return fit;
}

std::string ConductivityFit::report() const {
  std::ostringstream os;
  os << "conductivity Q_x = -kappa dT/dx (errors in both, through the origin): "
     << (converged ? "converged" : "NOT converged: " + message) << "\n  kappa = " << format(kappa.slope)
     << "; bootstrap " << format(kappa.slope_bootstrap) << "\n  window x in [" << fmt(x_lo) << ", " << fmt(x_hi)
     << "], " << kappa.cells << " cells, chi2/ndf = " << fmt(kappa.chi2) << "/" << kappa.ndf
     << " (p = " << fmt(kappa.p_value) << ")\n";
  if (ratio.converged)
    os << "  Q = -c rho f_c dT/dx: c = " << format(ratio.slope) << " (paper: 1), chi2/ndf = " << fmt(ratio.chi2) << "/"
       << ratio.ndf << " (p = " << fmt(ratio.p_value) << ")\n";
  os << "  " << summary << "\n";
  return os.str();
}

}  // namespace granular::fit
