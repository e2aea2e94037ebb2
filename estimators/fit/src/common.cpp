// granular fits — shared helpers: intervals, formatting, threads, Ceres options.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <exception>
#include <mutex>
#include <numeric>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <gsl/gsl_cdf.h>

#include "detail.hpp"
#include "minimise.hpp"

namespace granular::fit {

void SolverOptions::validate(const std::string& where) const {
  auto positive = [&](double v, const char* field) {
    if (!(v > 0.0) || !std::isfinite(v))
      throw std::invalid_argument(where + ".solver." + field + " = " + detail::fmt(v) + ": must be finite and > 0");
  };
  positive(function_tolerance, "function_tolerance");
  positive(gradient_tolerance, "gradient_tolerance");
  positive(parameter_tolerance, "parameter_tolerance");
  if (max_iterations < 1)
    throw std::invalid_argument(where + ".solver.max_iterations = " + std::to_string(max_iterations) +
                                ": must be >= 1");
}

double two_sided_z(double level) {
  detail::validate_level(level, "two_sided_z: level");
  return gsl_cdf_ugaussian_Pinv(0.5 + 0.5 * level);
}

std::string format(const Estimate& e, int precision) {
  std::ostringstream os;
  os << detail::fmt(e.value, precision);
  if (std::isfinite(e.sigma)) os << " ± " << detail::fmt(e.sigma, precision);
  if (e.has_interval())
    os << " (" << detail::fmt(100.0 * e.level, 3) << "% [" << detail::fmt(e.low, precision) << ", "
       << detail::fmt(e.high, precision) << "])";
  return os.str();
}

namespace detail {

std::mt19937_64 replicate_rng(std::uint64_t seed, std::uint64_t r) {
  std::seed_seq seq{static_cast<std::uint32_t>(seed), static_cast<std::uint32_t>(seed >> 32),
                    static_cast<std::uint32_t>(r), static_cast<std::uint32_t>(r >> 32)};
  return std::mt19937_64(seq);
}

unsigned thread_count(unsigned requested, std::size_t n) {
  unsigned t = requested ? requested : std::max(1u, std::thread::hardware_concurrency());
  if (n < t) t = static_cast<unsigned>(std::max<std::size_t>(1, n));
  return t;
}

void parallel_for(std::size_t n, unsigned threads, const std::function<void(std::size_t, unsigned)>& body) {
  const unsigned t = thread_count(threads, n);
  if (t <= 1) {
    for (std::size_t i = 0; i < n; ++i) body(i, 0);
    return;
  }
  std::atomic<std::size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  std::vector<std::thread> pool;
  for (unsigned w = 0; w < t; ++w)
    pool.emplace_back([&, w] {
      for (std::size_t i; (i = next.fetch_add(1)) < n;) {
        try {
          body(i, w);
        } catch (...) {
          std::lock_guard lock(error_mutex);
          if (!error) error = std::current_exception();
          next = n;
        }
      }
    });
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return kNaN;
  std::sort(v.begin(), v.end());
  const double h = q * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(h));
  const std::size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (h - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

double sample_sd(std::span<const double> v) {
  if (v.size() < 2) return kNaN;
  const double m = std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  double s = 0.0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size() - 1));
}

void set_percentile_interval(Estimate& e, const std::vector<double>& replicates, double level,
                             const std::string& method) {
  e.level = level;
  e.low = quantile(replicates, 0.5 - 0.5 * level);
  e.high = quantile(replicates, 0.5 + 0.5 * level);
  e.interval_method = method;
}

void set_normal_interval(Estimate& e, double level, const std::string& method) {
  e.level = level;
  const double z = two_sided_z(level);
  e.low = e.value - z * e.sigma;
  e.high = e.value + z * e.sigma;
  e.interval_method = method;
}

void validate_level(double level, const std::string& where) {
  if (!(level > 0.0 && level < 1.0)) throw std::invalid_argument(where + " = " + fmt(level) + ": must be in (0, 1)");
}

std::string fmt(double x, int precision) {
  std::ostringstream os;
  os.precision(precision);
  os << x;
  return os.str();
}

ceres::GradientProblemSolver::Options gradient_options(const SolverOptions& s) {
  ceres::GradientProblemSolver::Options o;
  o.line_search_direction_type = ceres::BFGS;  // few parameters: full BFGS
  o.function_tolerance = s.function_tolerance;
  o.gradient_tolerance = s.gradient_tolerance;
  o.parameter_tolerance = s.parameter_tolerance;
  o.max_num_iterations = s.max_iterations;
  o.logging_type = ceres::SILENT;
  o.minimizer_progress_to_stdout = false;
  return o;
}

MinimiseResult finish(const ceres::GradientProblemSolver::Summary& summary, const ceres::GradientProblem& problem,
                      std::vector<double> x, double accept_gradient) {
  MinimiseResult r;
  r.iterations = static_cast<int>(summary.iterations.size());
  std::vector<double> g(x.size(), kNaN);
  double cost = kNaN;
  const bool ok = problem.Evaluate(x.data(), &cost, g.data());
  r.cost = cost;
  r.gradient_norm = 0.0;
  for (double gi : g) r.gradient_norm = std::max(r.gradient_norm, std::abs(gi));
  bool finite = ok && std::isfinite(cost);
  for (double xi : x) finite = finite && std::isfinite(xi);
  r.converged = finite && (summary.termination_type == ceres::CONVERGENCE ||
                           (summary.IsSolutionUsable() && r.gradient_norm < accept_gradient));
  if (!r.converged)
    r.message = "Ceres: " + summary.message + " (gradient max-norm " + fmt(r.gradient_norm) + " after " +
                std::to_string(r.iterations) + " iterations)";
  r.x = std::move(x);
  return r;
}

}  // namespace detail
}  // namespace granular::fit
