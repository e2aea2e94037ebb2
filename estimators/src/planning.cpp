// How long to run for a target error; see planning.hpp for the formulas.
#include "granular/estimators/planning.hpp"

#include <gsl/gsl_cdf.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <string>

#include "granular/estimators/estimator.hpp"

namespace granular::estimators {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double to_number(const std::map<std::string, std::string>& run, const std::string& key) {
  auto it = run.find(key);
  if (it == run.end()) return kNaN;
  try {
    std::size_t used = 0;
    const double v = std::stod(it->second, &used);
    return used == it->second.size() && std::isfinite(v) ? v : kNaN;
  } catch (const std::exception&) {
    return kNaN;
  }
}

std::string g3(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3g", v);
  return b;
}

// "40x", "1.5x"
std::string times(double f) {
  char b[32];
  std::snprintf(b, sizeof b, f >= 10 ? "%.0fx" : "%.1fx", f);
  return b;
}

// Scales the factor of a plan into time, collisions and CPU time.
void fill_costs(ResultPlan& p, const RunCost& cost) {
  p.time_needed = p.factor * p.observed_time;
  const bool have_time = std::isfinite(cost.simulated_time) && cost.simulated_time > 0;
  if (have_time && std::isfinite(cost.collisions)) {
    p.collisions_needed = p.time_needed * cost.collisions / cost.simulated_time;
  }
  if (have_time && std::isfinite(cost.cpu_seconds)) {
    p.cpu_seconds_needed = p.time_needed * cost.cpu_seconds / cost.simulated_time;
  }
}

void add_note(std::string& note, const std::string& more) {
  if (!note.empty()) note += "; ";
  note += more;
}

}  // namespace

RunCost run_cost(const std::map<std::string, std::string>& run) {
  RunCost c;
  c.simulated_time = to_number(run, "simulated_time");
  if (!std::isfinite(c.simulated_time)) c.simulated_time = to_number(run, "time_end") - to_number(run, "time_start");
  if (!(c.simulated_time > 0)) c.simulated_time = kNaN;
  c.collisions = to_number(run, "collisions");
  c.cpu_seconds = to_number(run, "cpu_seconds");
  if (!(c.cpu_seconds > 0)) c.cpu_seconds = kNaN;
  return c;
}

ErrorTarget parse_error_target(std::string_view text) {
  ErrorTarget t;
  t.text = std::string(text);
  std::string s(text);
  if (!s.empty() && s.back() == '%') {
    t.relative = true;
    s.pop_back();
  }
  double v = kNaN;
  std::size_t used = 0;
  try {
    v = std::stod(s, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (s.empty() || used != s.size() || !std::isfinite(v) || !(v > 0)) {
    throw std::invalid_argument("ERROR = " + t.text +
                                ": must be a positive number (an absolute error) or a percentage such as 5%");
  }
  t.value = t.relative ? v / 100.0 : v;
  return t;
}

double predicted_error(double error, double observed_time, double time) {
  if (!(observed_time > 0) || !(time > 0)) return kNaN;
  return error * std::sqrt(observed_time / time);
}

double plan_factor(double error, double tau, bool converged, double observed_time, double target) {
  if (!std::isfinite(error) || !(target > 0) || !(observed_time > 0)) return kNaN;
  double f = (error / target) * (error / target);
  if (!converged && std::isfinite(tau)) f = std::max(f, kConvergeTaus * tau / observed_time);
  return f;
}

std::vector<std::string> statistical_results(const std::vector<NamedArray>& results) {
  std::vector<std::string> names;
  for (const NamedArray& a : results) {
    if (a.integer) continue;
    if (find_array_or_null(results, a.name + "_err") && find_array_or_null(results, a.name + "_tau") &&
        find_array_or_null(results, a.name + "_converged")) {
      names.push_back(a.name);
    }
  }
  return names;
}

ResultPlan plan_result(const std::string& name, const std::vector<NamedArray>& results, const std::string& array,
                       const RunCost& cost, const ErrorTarget& target) {
  const NamedArray& x = find_array(results, array);
  const NamedArray& err = find_array(results, array + "_err");
  const NamedArray& tau = find_array(results, array + "_tau");
  const NamedArray& conv = find_array(results, array + "_converged");
  const std::size_t n = x.size();
  if (x.integer || err.size() != n || tau.size() != n || conv.size() != n || !conv.integer) {
    throw std::out_of_range(array + ": " + array + "_err, _tau and _converged do not match it");
  }
  ResultPlan p;
  p.name = name;
  p.unit = x.unit;
  p.shape = x.shape;
  p.target = target;
  const NamedArray* observed = find_array_or_null(results, "observed");
  p.observed_time = observed != nullptr && !observed->f64.empty() ? observed->f64[0] : kNaN;
  double worst = -1.0;
  double conv_f = kNaN;
  for (std::size_t c = 0; c < n; ++c) {
    const double v = x.f64[c], e = err.f64[c], t = tau.f64[c];
    const bool ok = conv.i64[c] != 0;
    if (!std::isfinite(v) || !std::isfinite(e)) {
      ++p.undefined;
      continue;
    }
    if (target.relative && std::abs(v) <= e) {
      ++p.near_zero;
      continue;
    }
    const double goal = target.absolute(v);
    const double f = plan_factor(e, t, ok, p.observed_time, goal);
    ++p.elements;
    if (!ok) {
      ++p.unconverged;
      if (std::isfinite(t) && p.observed_time > 0) {
        const double fc = std::max(2.0, kConvergeTaus * t / p.observed_time);
        conv_f = std::isfinite(conv_f) ? std::max(conv_f, fc) : fc;
      }
    }
    if (f > 1.0) ++p.missing;
    if (std::isfinite(f) && f > worst) {
      worst = f;
      p.worst = c;
      p.value = v, p.error = e, p.tau = t, p.converged = ok, p.target_error = goal;
      p.factor = f;
    }
  }
  p.converge_factor = conv_f;
  p.reliable = p.elements > 0 && p.unconverged == 0;
  if (p.elements == 0) {
    add_note(p.note, n == 0            ? "empty (e.g. slice results without slices: set slices=Y,...)"
                     : p.near_zero > 0 ? "every element is within its error of 0: give an absolute target"
                                       : "no element with a finite value and error");
  } else {
    fill_costs(p, cost);
    if (p.unconverged > 0) {
      add_note(p.note, std::to_string(p.unconverged) + " of " + std::to_string(p.elements) +
                           " elements not converged: their errors are underestimated, so the plan asks at least "
                           "for a run that converges (" +
                           g3(kConvergeTaus) + " tau_int) and is a lower bound");
    }
  }
  if (p.near_zero > 0 && p.elements > 0) {
    add_note(p.note, std::to_string(p.near_zero) + " elements within their error of 0 left out (relative target)");
  }
  if (p.undefined > 0) add_note(p.note, std::to_string(p.undefined) + " undefined elements left out");
  const NamedArray* windows = find_array_or_null(results, "windows");
  if (windows != nullptr && windows->integer && !windows->i64.empty() && windows->i64[0] < 64) {
    add_note(p.note, "only " + std::to_string(windows->i64[0]) +
                         " windows: the errors themselves are uncertain; a shorter window gives more");
  }
  return p;
}

double interval_error(double low, double high, double level) {
  if (!std::isfinite(low) || !std::isfinite(high) || !(high >= low) || !(level > 0) || !(level < 1)) return kNaN;
  return 0.5 * (high - low) / gsl_cdf_ugaussian_Pinv(0.5 * (1.0 + level));
}

ResultPlan plan_alpha(const std::string& name, const AlphaFit& fit, const RunCost& cost, const ErrorTarget& target) {
  ResultPlan p;
  p.name = name;
  p.target = target;
  p.observed_time = fit.observed_time;
  p.value = fit.value;
  p.error = fit.error;
  p.converged = fit.converged;
  if (!std::isfinite(fit.value) || !std::isfinite(fit.error) || !(fit.flights > 0)) {
    p.undefined = 1;
    p.note = "no fitted value with an error";
    return p;
  }
  p.elements = 1;
  p.target_error = target.absolute(fit.value);
  const double n_factor = (fit.error / p.target_error) * (fit.error / p.target_error);
  const double needed = fit.flights * n_factor;
  const double total = fit.flights_total > 0 ? fit.flights_total : fit.flights;
  p.factor = needed / total;  // flights accrue in proportion to the observed time
  if (p.factor > 1.0) p.missing = 1;
  if (!fit.converged) p.unconverged = 1;
  p.reliable = fit.converged;
  if (std::isfinite(p.observed_time)) fill_costs(p, cost);
  add_note(p.note, "needs " + g3(needed) + " flights in the fit (has " + g3(fit.flights) + ")");
  if (!fit.converged) add_note(p.note, "the fit did not converge: the error is not reliable");
  if (fit.raw_cap > 0 && needed > fit.raw_cap) {
    add_note(p.note, "free-times keeps at most raw_cap = " + g3(fit.raw_cap) +
                         " raw values: raise free-times.raw_cap to at least " + g3(needed));
  }
  return p;
}

std::string convergence_line(const std::vector<const Estimator*>& estimators, const RunCost& cost,
                             const std::string& file) {
  std::string parts;
  double factor = kNaN;
  std::string slowest;
  for (const Estimator* e : estimators) {
    const std::vector<NamedArray>& res = e->results();
    std::vector<std::string> names;
    std::size_t bad = 0, all = 0;
    for (const std::string& a : statistical_results(res)) {
      const NamedArray& x = find_array(res, a);
      const NamedArray& conv = find_array(res, a + "_converged");
      const NamedArray& tau = find_array(res, a + "_tau");
      const double obs = find_array(res, "observed").f64.at(0);
      std::size_t here = 0;
      for (std::size_t c = 0; c < x.size(); ++c) {
        if (!std::isfinite(x.f64[c])) continue;  // undefined (e.g. an empty cell): nothing to converge
        ++all;
        if (conv.i64[c] != 0) continue;
        ++here;
        if (std::isfinite(tau.f64[c]) && obs > 0) {
          const double f = std::max(2.0, kConvergeTaus * tau.f64[c] / obs);
          if (!std::isfinite(factor) || f > factor) {
            factor = f;
            slowest = e->name() + "." + a;
          }
        }
      }
      if (here > 0) names.push_back(a);
      bad += here;
    }
    if (names.empty()) continue;
    std::string list;
    for (std::size_t i = 0; i < names.size() && i < 3; ++i) list += (i ? ", " : "") + names[i];
    if (names.size() > 3) list += ", +" + std::to_string(names.size() - 3) + " more";
    if (!parts.empty()) parts += "; ";
    parts += e->name() + " (" + list + ": " + std::to_string(bad) + " of " + std::to_string(all) + " values)";
  }
  if (parts.empty()) return {};
  std::string line = "not converged: " + parts;
  if (std::isfinite(factor)) {
    line += ": run about " + times(factor) + " longer";
    if (std::isfinite(cost.collisions)) line += " (~" + g3(factor * cost.collisions) + " collisions)";
    line += " for converged errors (slowest: " + slowest + ")";
  } else {
    line += ": the run is too short for any error (fewer than 2 windows)";
  }
  line += "; granular plan " + file + " --all says more";
  return line;
}

}  // namespace granular::estimators
