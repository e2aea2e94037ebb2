// granular fits — the paper's survival model with its short-time cut-off.
//
// Denniston & Li (1999) report N(tau) ~ tau^-alpha, alpha = 2.75 +- 0.05, with
// "a short-time cut-off where N(tau) -> constant as tau -> 0". The model fitted
// here is the simplest one with both limits (a Lomax / Pareto-II survival):
//
//     N(tau) = A (1 + tau / tau0)^(-alpha)
//
//   tau << tau0: N -> A (the number of flights, or of grains at tau = 0);
//   tau >> tau0: N ~ A tau0^alpha tau^-alpha.
// Its alpha (`alpha_survival`) is the exponent of this survival curve. The
// paper's N(tau) is the unnormalised histogram (density) of free times, and
// the paper's model read that way is the Lomax density
//     -dN/dtau = A alpha/tau0 (1 + tau/tau0)^-(alpha+1),
// which also tends to a constant as tau -> 0 (the paper's short-time
// cut-off) and decays with the density exponent alpha + 1. So the number
// comparable with the paper's 2.75 is `alpha_density` = alpha_survival + 1
// (`paper_alpha()`); see docs/fits.md, "The exponent convention".
//
// The fit is weighted least squares on ln N at the points tau_j:
//     r_j = sqrt(N_j) (ln N_j - ln A + alpha ln(1 + tau_j / tau0)),
// i.e. Poisson weights (Var ln N ~ 1/N), in parameters (ln A, ln tau0, alpha),
// solved with Ceres (Levenberg–Marquardt). Points of a survival curve are
// cumulative counts and so strongly correlated: the covariance interval
// (ceres::Covariance) treats them as independent and is too narrow. Fit from
// raw samples to get a bootstrap interval over groups, which is honest. For
// the exponent itself the maximum-likelihood fit (powerlaw.hpp) is primary;
// this fit is for comparison with the paper's figure.
#pragma once

#include <cstddef>
#include <span>
#include <string>
#include <vector>

#include "granular/fit/powerlaw.hpp"
#include "granular/fit/result.hpp"

namespace granular::fit {

// N(tau_j): the number of flights longer than tau_j.
struct SurvivalCurve {
  std::vector<double> tau;
  std::vector<double> n_surviving;
};

// From raw samples: N(tau_j) = n * S_KM(tau_j), the Kaplan–Meier survival
// (the plain empirical survival when nothing is censored) times the number of
// samples. `tau` must be increasing and > 0.
SurvivalCurve survival_curve(const Samples& samples, std::span<const double> tau);
// From a histogram: N(edges_i) = sum of counts in bins i, i+1, ... (so the
// curve has one point per bin, at its lower edge).
SurvivalCurve survival_curve(const Histogram& histogram);

struct SurvivalModelOptions {
  double tau_lo = 0.0;  // fit window [tau_lo, tau_hi] ...
  double tau_hi = kInf;
  double min_count = 10.0;  // ... and points with N_j >= min_count only
  double level = 0.9;       // interval level
  SolverOptions solver;
  // Only for the fit from raw samples: bootstrap over groups (0: none).
  std::size_t bootstrap_replicates = 200;
  std::uint64_t seed = 19990301;
  void validate() const;
};

struct SurvivalModelFit {
  Estimate alpha_survival;  // alpha of the model's survival curve
  Estimate alpha_density;   // alpha_survival + 1: compare with the paper's 2.75
  Estimate tau0;            // the cut-off time
  Estimate amplitude;       // A
  double tau_lo = kNaN;     // the window actually used (first / last point)
  double tau_hi = kNaN;
  std::size_t points = 0;  // points in the window
  double chi2 = kNaN;      // sum r_j^2 at the estimate (independent-Poisson)
  int ndf = 0;             // points - 3
  int iterations = 0;
  std::vector<double> bootstrap_alpha;
  bool converged = false;
  std::string message;
  double paper_alpha() const { return alpha_density.value; }  // the paper's alpha (density)
  std::string report() const;
};

// Interval from ceres::Covariance (value -+ z sigma; too narrow, see above).
SurvivalModelFit fit_survival_model(const SurvivalCurve& curve, const SurvivalModelOptions& options = {});
// Builds the curve at `tau` and, with bootstrap_replicates > 0, replaces the
// interval by the bootstrap percentile interval over groups.
SurvivalModelFit fit_survival_model(const Samples& samples, std::span<const double> tau,
                                    const SurvivalModelOptions& options = {});

}  // namespace granular::fit
