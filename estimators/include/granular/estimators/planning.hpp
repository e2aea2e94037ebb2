// granular estimators — how long to run: from a result's current error bar and
// its integrated autocorrelation time, the simulated time, collisions and CPU
// time that reach a target error (docs/estimators.md, "Planning a run").
//
// A time average's variance over an observed time T is 2 tau_int var / T
// (block averaging measures it, blocking.hpp), so at fixed tau_int its error
// falls as T^-1/2 and a target error needs
//     T_needed = T_obs (err / target)^2.
// The estimate rests on the error being right, which blocking says only when
// the result converged. A result that did not converge has an error that is
// too small (the blocking never reached the plateau of the variance); for it
// the planner also asks for a run long enough to converge: a blocking analysis
// passes once the series holds kMinBlocks = 8 blocks each about
// 2 g = 4 tau_int long, T >= kConvergeTaus tau_int = 32 tau_int, with the tau_int
// measured now (itself a lower bound). Such a plan is flagged unreliable.
//
// The power-law exponent alpha fitted by `granular fit` has a bootstrap error
// that falls as n^-1/2 with the number n of flights fitted; flights accrue in
// proportion to the simulated time.
#pragma once

#include <cmath>
#include <cstddef>
#include <limits>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "granular/estimators/named_array.hpp"

namespace granular::estimators {

class Estimator;

// T >= kConvergeTaus tau_int: the run a blocking analysis needs to converge.
inline constexpr double kConvergeTaus = 32.0;

// What the measured part behind a results file cost (NaN: unknown).
struct RunCost {
  double simulated_time = std::numeric_limits<double>::quiet_NaN();  // [time]
  double collisions = std::numeric_limits<double>::quiet_NaN();      // pair collisions
  double cpu_seconds = std::numeric_limits<double>::quiet_NaN();  // of the simulation (unknown for a replayed stream)
};

// From a results file's /run attributes: simulated_time (else time_end -
// time_start), collisions, cpu_seconds. Missing or unreadable keys stay NaN.
RunCost run_cost(const std::map<std::string, std::string>& run);

// A target error: absolute ("0.002", in the result's unit) or relative to
// |value| ("5%").
struct ErrorTarget {
  double value = 0.0;  // absolute error, or the fraction (0.05 for "5%")
  bool relative = false;
  std::string text;  // as given
  double absolute(double result_value) const { return relative ? value * std::abs(result_value) : value; }
};
// Throws std::invalid_argument("ERROR = TEXT: ...") for anything but a
// positive finite number, optionally followed by %.
ErrorTarget parse_error_target(std::string_view text);

// The error a run of `time` would have, from one of `observed_time` with
// error `error` (fixed tau_int): error sqrt(observed_time / time).
double predicted_error(double error, double observed_time, double time);

// The plan for one element: the factor f = T_needed / T_obs (< 1: the target
// is met already; NaN: undefined element).
double plan_factor(double error, double tau, bool converged, double observed_time, double target);

// The plan for one named result (every element of an array).
struct ResultPlan {
  std::string name;  // "stress.slice_bulk_dy_sigma_yy", "alpha"
  std::string unit;
  std::vector<std::size_t> shape;  // {} for a scalar
  ErrorTarget target;
  std::size_t elements = 0;     // elements planned (finite value and error)
  std::size_t undefined = 0;    // NaN value or error: not planned
  std::size_t near_zero = 0;    // relative target and |value| <= error: not planned (5% of ~0 is no target)
  std::size_t unconverged = 0;  // planned elements whose error did not converge
  std::size_t missing = 0;      // planned elements whose error exceeds the target
  // The element that needs the longest run (the worst), and its numbers.
  std::size_t worst = 0;  // flat index (row-major)
  double value = std::numeric_limits<double>::quiet_NaN();
  double error = std::numeric_limits<double>::quiet_NaN();
  double tau = std::numeric_limits<double>::quiet_NaN();  // [time]
  bool converged = false;
  double target_error = std::numeric_limits<double>::quiet_NaN();  // absolute, for the worst element
  // T_needed / T_obs for the worst element (the whole run, not the extra part).
  double factor = std::numeric_limits<double>::quiet_NaN();
  // T_needed / T_obs for every unconverged element to converge (kConvergeTaus
  // tau_int); NaN when every element converged.
  double converge_factor = std::numeric_limits<double>::quiet_NaN();
  double observed_time = std::numeric_limits<double>::quiet_NaN();       // [time] T_obs of the estimator
  double time_needed = std::numeric_limits<double>::quiet_NaN();         // [time] factor * T_obs
  double collisions_needed = std::numeric_limits<double>::quiet_NaN();   // NaN: collisions unknown
  double cpu_seconds_needed = std::numeric_limits<double>::quiet_NaN();  // NaN: CPU time unknown
  bool reliable = false;                                                 // every planned element converged
  std::string note;  // why not reliable, what else to know ("" if nothing)
};

// The statistical results of an estimator's results list: the arrays X with
// X_err, X_tau and X_converged beside them, in list order.
std::vector<std::string> statistical_results(const std::vector<NamedArray>& results);

// Plans result `array` of an estimator's `results` (as Estimator::results()
// or a results file's /estimators/NAME/results). `name` is how it is shown.
// Throws std::out_of_range when `array` (or its _err/_tau/_converged) is absent.
ResultPlan plan_result(const std::string& name, const std::vector<NamedArray>& results, const std::string& array,
                       const RunCost& cost, const ErrorTarget& target);

// alpha from `granular fit`: its value and bootstrap error from `flights`
// fitted flights, out of `flights_total` completed in the observed time (more
// when raw values were capped); `raw_cap` is the most raw values the
// estimator keeps (0: unknown).
struct AlphaFit {
  double value = std::numeric_limits<double>::quiet_NaN();
  double error = std::numeric_limits<double>::quiet_NaN();
  bool converged = false;
  double flights = std::numeric_limits<double>::quiet_NaN();
  double flights_total = std::numeric_limits<double>::quiet_NaN();
  double observed_time = std::numeric_limits<double>::quiet_NaN();  // [time] of the free-times estimator
  double raw_cap = 0.0;
};
// The standard error a two-sided interval [low, high] at `level` (0.9)
// stands for: (high - low) / (2 z), z the normal quantile of (1 + level)/2.
// NaN when the interval or the level is not usable.
double interval_error(double low, double high, double level);
// Flights needed n (err / target)^2; time T_obs n_needed / flights_total.
ResultPlan plan_alpha(const std::string& name, const AlphaFit& fit, const RunCost& cost, const ErrorTarget& target);

// The closing line of `granular run --out` and `granular estimate`: "" when
// every statistical result of every estimator converged, else one line naming
// the unconverged results (per estimator: which arrays, how many elements)
// and how much longer to run for converged errors, ending with the
// `granular plan` command for `file`.
std::string convergence_line(const std::vector<const Estimator*>& estimators, const RunCost& cost,
                             const std::string& file);

}  // namespace granular::estimators
