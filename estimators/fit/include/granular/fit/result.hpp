// granular fits — the pieces every fit result shares.
//
// Every fit in granular::fit returns a plain struct that says
//   - the estimate and its uncertainty (an `Estimate`: value, standard error,
//     an interval at a stated confidence level and how that interval was made),
//   - the window of data it used (x_min, cells, tau range) and how many samples,
//   - whether it converged, and when it did not, a sentence saying why
//     (`converged`, `message`).
// A fit that cannot be done (too few samples above every candidate x_min, a
// solver that did not converge) returns converged = false with NaN estimates
// and a message; it does not throw. Arguments that are wrong in themselves
// (a negative sample, mismatched array lengths, a confidence level outside
// (0, 1)) throw std::invalid_argument with a message naming the argument.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

namespace granular::fit {

inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
inline constexpr double kInf = std::numeric_limits<double>::infinity();

// A point estimate with its uncertainty.
struct Estimate {
  double value = kNaN;          // the point estimate
  double sigma = kNaN;          // standard error (see `sigma_method`)
  double low = kNaN;            // lower end of the interval at `level`
  double high = kNaN;           // upper end of the interval at `level`
  double level = kNaN;          // two-sided confidence level of [low, high], e.g. 0.9
  std::string sigma_method;     // e.g. "asymptotic (observed Fisher information)"
  std::string interval_method;  // e.g. "bootstrap percentile, 200 replicates over groups"

  bool has_interval() const { return std::isfinite(low) && std::isfinite(high); }
  bool contains(double x) const { return has_interval() && low <= x && x <= high; }
};

// Controls of the Ceres solvers behind every fit. The defaults are tighter
// than Ceres' own (which stop near 1e-8 relative): fits here are cheap and
// the tests compare with closed forms to ~1e-9.
struct SolverOptions {
  double function_tolerance = 1e-14;   // relative change of the cost
  double gradient_tolerance = 1e-12;   // max-norm of the (projected) gradient
  double parameter_tolerance = 1e-12;  // relative change of the parameters
  int max_iterations = 500;

  // Throws std::invalid_argument naming the field when a value is not usable.
  void validate(const std::string& where) const;
};

// The standard normal quantile z with P(|Z| <= z) = level (1.645 for 0.9).
double two_sided_z(double level);

// "2.7512 ± 0.0553 (90% [2.662, 2.843])": a one-line rendering of an estimate.
std::string format(const Estimate& e, int precision = 4);

}  // namespace granular::fit
