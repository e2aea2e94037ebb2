// granular fits — one-line wrappers of ceres::GradientProblemSolver (private).
//
// Every likelihood here is minimised as a *mean* negative log-likelihood, so
// the cost and its gradient are O(1) whatever the sample size and absolute
// tolerances mean the same thing for 10^3 and 10^7 samples.
#pragma once

#include <array>
#include <cmath>
#include <string>
#include <vector>

#include <ceres/autodiff_first_order_function.h>
#include <ceres/gradient_problem.h>
#include <ceres/gradient_problem_solver.h>
#include <ceres/numeric_diff_first_order_function.h>

#include "granular/fit/result.hpp"

namespace granular::fit::detail {

struct MinimiseResult {
  std::vector<double> x;
  double cost = kNaN;
  double gradient_norm = kNaN;  // max-norm at the solution
  int iterations = 0;
  bool converged = false;
  std::string message;  // Ceres' report when !converged
};

ceres::GradientProblemSolver::Options gradient_options(const SolverOptions& s);

// Ceres stops with FAILURE when a line search can no longer decrease a cost
// that is already at its minimum to rounding; such a stop is accepted when
// the gradient there is below `accept_gradient`.
MinimiseResult finish(const ceres::GradientProblemSolver::Summary& summary, const ceres::GradientProblem& problem,
                      std::vector<double> x, double accept_gradient);

// F: struct with template <class T> bool operator()(const T* x, T* cost) const.
template <int N, class F>
MinimiseResult minimise_autodiff(const F& f, const std::array<double, N>& x0, const SolverOptions& s,
                                 double accept_gradient = 1e-7) {
  ceres::GradientProblem problem(new ceres::AutoDiffFirstOrderFunction<F, N>(new F(f)));
  std::vector<double> x(x0.begin(), x0.end());
  ceres::GradientProblemSolver::Summary summary;
  ceres::Solve(gradient_options(s), problem, x.data(), &summary);
  return finish(summary, problem, std::move(x), accept_gradient);
}

// F: struct with bool operator()(const double* x, double* cost) const.
// Central differences: gradients good to ~1e-10 on an O(1) cost.
template <int N, class F>
MinimiseResult minimise_numeric(const F& f, const std::array<double, N>& x0, const SolverOptions& s,
                                double accept_gradient = 1e-6) {
  ceres::GradientProblem problem(new ceres::NumericDiffFirstOrderFunction<F, ceres::CENTRAL, N>(new F(f)));
  std::vector<double> x(x0.begin(), x0.end());
  ceres::GradientProblemSolver::Summary summary;
  ceres::Solve(gradient_options(s), problem, x.data(), &summary);
  return finish(summary, problem, std::move(x), accept_gradient);
}

}  // namespace granular::fit::detail
