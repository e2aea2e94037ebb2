// granular fits — heat conduction across the chute (Denniston & Li Fig. 3d).
//
// The paper relates the heat flux Q = F + sigma.v to the gradient of the
// granular temperature T = (<v_x^2> + <(v_y - <v_y>)^2>) / 2 by Q = -kappa grad T
// and finds kappa = rho f_c (rho the number density, f_c the collision
// frequency). Across the chute only x matters: Q_x(x) = -kappa dT/dx.
//
// Input: one entry per cell across the chute with Q_x, g = dT/dx and (for the
// comparison) rho f_c, each with its standard error. Both Q and g are
// measured with error, so the fit is an errors-in-variables (Deming / total
// least squares) fit through the origin,
//
//     minimise  sum_i [ (Q_i + kappa g*_i)^2 / sQ_i^2 + (g_i - g*_i)^2 / sg_i^2 ]
//
// over kappa and the latent true gradients g*_i, solved with Ceres. Profiling
// out g*_i gives the effective-variance form
//     chi2(kappa) = sum_i (Q_i + kappa g_i)^2 / (sQ_i^2 + kappa^2 sg_i^2),
// which is what the minimum equals. kappa's standard error is from
// ceres::Covariance of the full problem (equivalently the curvature of the
// profiled chi2); a second interval comes from a bootstrap over cells.
//
// A single kappa is the right model only if kappa is uniform; the paper's
// claim is local, kappa(x) = rho(x) f_c(x). So, given rho f_c, the fit also
// returns the scale c of Q = -c (rho f_c) g (the paper: c = 1) with the same
// errors-in-variables treatment (the regressor u_i = (rho f_c)_i g_i carries
// the errors of both factors), and compares cell by cell:
//     kappa_i = -Q_i / g_i,   r_i = kappa_i / (rho f_c)_i,
//     z_i = (Q_i + (rho f_c)_i g_i) / sqrt(sQ^2 + (rho f_c sg)^2 + (g s_rhofc)^2)
// (z_i equals (r_i - 1)/sigma(r_i) to first order but stays defined where
// g_i -> 0). A cell "holds" when |z_i| <= z_hold (default 2 sigma), "fails"
// otherwise, and is "unresolved" when |g_i| < min_gradient_sigma * sg_i: there
// both sides vanish and the cell cannot test the relation (the chute's
// centre, where T is flat by symmetry).
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "granular/fit/result.hpp"

namespace granular::fit {

struct ConductivityCell {
  double x = 0.0;           // cell centre across the chute
  double q = 0.0;           // Q_x
  double q_err = 0.0;       // its standard error (> 0)
  double grad_t = 0.0;      // dT/dx
  double grad_t_err = 0.0;  // its standard error (>= 0; 0 = exact regressor)
  double rho_fc = kNaN;     // rho f_c (NaN: no comparison for this cell)
  double rho_fc_err = 0.0;  // its standard error (>= 0)
};

struct ConductivityOptions {
  double x_lo = -kInf;  // cells with x in [x_lo, x_hi] are used
  double x_hi = kInf;
  double level = 0.9;                      // interval level
  std::size_t bootstrap_replicates = 200;  // over cells; 0: none
  std::uint64_t seed = 19990302;
  double z_hold = 2.0;              // |z_i| <= z_hold: the relation holds in cell i
  double min_gradient_sigma = 2.0;  // |g_i| < this * sg_i: unresolved
  SolverOptions solver;
  void validate() const;
};

enum class CellVerdict { holds, fails, unresolved, no_comparison, outside_window };
const char* name(CellVerdict v);

struct CellComparison {
  double x = 0.0;
  double kappa = kNaN;      // -Q_i / g_i
  double kappa_err = kNaN;  // first-order propagation
  double rho_fc = kNaN;
  double rho_fc_err = kNaN;
  double ratio = kNaN;  // kappa_i / (rho f_c)_i
  double ratio_err = kNaN;
  double z = kNaN;  // residual of Q = -rho f_c g in sigmas
  CellVerdict verdict = CellVerdict::no_comparison;
};

// A run of neighbouring cells (in x order) with one verdict.
struct CellRange {
  double x_first = kNaN;
  double x_last = kNaN;
  std::size_t cells = 0;
  CellVerdict verdict = CellVerdict::holds;
};

// The errors-in-variables proportional fit y = -s * u (both with errors).
struct ProportionalFit {
  // sigma from ceres::Covariance; interval value -+ z sigma.
  Estimate slope;
  // Bootstrap percentile interval over cells (NaN when no replicates).
  Estimate slope_bootstrap;
  std::size_t cells = 0;
  double chi2 = kNaN;     // at the minimum (= the profiled effective-variance chi2)
  int ndf = 0;            // cells - 1
  double p_value = kNaN;  // P(chi2_ndf > chi2): small means the model is wrong
  int iterations = 0;
  bool converged = false;
  std::string message;
};

struct ConductivityFit {
  ProportionalFit kappa;  // Q = -kappa g
  ProportionalFit ratio;  // Q = -c rho f_c g (c = 1 in the paper); needs rho_fc
  double x_lo = kNaN;     // the window used (first and last cell in it)
  double x_hi = kNaN;
  std::vector<CellComparison> cells;  // every input cell, input order
  std::vector<CellRange> ranges;      // runs of equal verdicts, in x order
  std::size_t cells_hold = 0, cells_fail = 0, cells_unresolved = 0;
  std::string summary;     // where the relation holds and where it fails
  bool converged = false;  // the kappa fit converged
  std::string message;
  std::string report() const;
};

ConductivityFit fit_conductivity(std::span<const ConductivityCell> cells, const ConductivityOptions& options = {});

// The errors-in-variables fit alone: y_i = -slope * u_i, errors sy_i (> 0) and
// su_i (>= 0). Exposed for other proportional relations.
ProportionalFit fit_proportional(std::span<const double> y, std::span<const double> sy, std::span<const double> u,
                                 std::span<const double> su, const ConductivityOptions& options = {});

}  // namespace granular::fit
