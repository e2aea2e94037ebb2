// granular_fit_bench — fit times for 10^7 free-time samples.
//
// Draws n samples — 30% uniform below 1 (a short-time cut-off), 70% Pareto
// with density exponent 2.75 above x_min = 1, 1% right-censored, grouped
// into 3000 "grains" (a separate Lomax sample, N = n (1 + tau/0.1)^-1.75,
// for the survival model) — then times, in wall-clock and process CPU seconds
// (getrusage: all threads):
//   sort + KS scan (closed-form exponent) + Ceres refinement,
//   the same with a 50-replicate group bootstrap (x_min re-selected),
//   the likelihood-ratio comparison, and the survival-model fit.
// Usage: granular_fit_bench [n = 1e7] [replicates = 50] [threads = 0 (all)]
#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <vector>

#include "granular/fit/powerlaw.hpp"
#include "granular/fit/survival_model.hpp"

namespace gf = granular::fit;

namespace {
double cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

// Wall and CPU seconds since construction.
struct Timer {
  std::chrono::steady_clock::time_point wall = std::chrono::steady_clock::now();
  double cpu = cpu_seconds();
  double wall_s() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - wall).count(); }
  double cpu_s() const { return cpu_seconds() - cpu; }
};
}  // namespace

int main(int argc, char** argv) {
  const auto n = static_cast<std::size_t>(argc > 1 ? std::atof(argv[1]) : 1e7);
  const auto reps = static_cast<std::size_t>(argc > 2 ? std::atof(argv[2]) : 50);
  const auto threads = static_cast<unsigned>(argc > 3 ? std::atoi(argv[3]) : 0);

  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> x(n);
  std::vector<std::uint8_t> c(n, 0);
  std::vector<std::uint64_t> g(n);
  for (std::size_t i = 0; i < n; ++i) {
    x[i] = u(rng) < 0.3 ? 1.0 - u(rng) : std::pow(1.0 - u(rng), -1.0 / 1.75);
    if (u(rng) < 0.01) {  // open at the end of the window: censored at an independent time
      const double cut = 10.0 * u(rng);
      if (x[i] > cut) {
        x[i] = cut;
        c[i] = 1;
      }
    }
    g[i] = i % 3000;
  }
  const gf::Samples s{x, c, g};
  std::printf("n = %zu samples (1%% censored, 3000 groups), %zu bootstrap replicates\n", n, reps);

  gf::PowerLawOptions o;
  o.bootstrap.replicates = 0;
  Timer t0;
  const gf::PowerLawFit f0 = gf::fit_power_law(s, o);
  const double t_fit = t0.wall_s(), c_fit = t0.cpu_s();
  std::printf(
      "sort + KS scan (%zu candidates) + Ceres refine: %.2f s wall, %.2f s CPU   alpha_density = %.4f, x_min = %.4g\n",
      f0.n_candidates, t_fit, c_fit, f0.alpha_density.value, f0.x_min.value);

  o.bootstrap.replicates = reps;
  o.bootstrap.threads = threads;
  Timer t1;
  const gf::PowerLawFit f1 = gf::fit_power_law(s, o);
  const double t_boot = t1.wall_s(), c_boot = t1.cpu_s();
  std::printf("same + %zu group bootstraps (%u threads): %.2f s wall, %.2f s CPU (%.3f CPU s per replicate)   %s\n",
              reps, threads, t_boot, c_boot, (c_boot - c_fit) / static_cast<double>(reps),
              gf::format(f1.alpha_density).c_str());

  Timer t2;
  const gf::PowerLawComparison cmp = gf::compare_power_law(s, f0);
  std::printf("likelihood ratios (3 alternatives): %.2f s wall, %.2f s CPU\n", t2.wall_s(), t2.cpu_s());
  std::printf("%s", cmp.report().c_str());

  for (std::size_t i = 0; i < n; ++i) x[i] = 0.1 * (std::pow(1.0 - u(rng), -1.0 / 1.75) - 1.0) + 1e-300;
  gf::SurvivalModelOptions so;
  so.bootstrap_replicates = 0;
  const std::vector<double> tau = gf::log_edges(1e-3, 1e3, 60);
  Timer t3;
  const gf::SurvivalModelFit sm = gf::fit_survival_model(gf::Samples{x}, tau, so);
  std::printf(
      "survival model (curve from samples + WLS): %.2f s wall, %.2f s CPU   alpha_survival = %.4f (1.75), "
      "alpha_density = %.4f (2.75, the paper's alpha), tau0 = %.4f (0.1)\n",
      t3.wall_s(), t3.cpu_s(), sm.alpha_survival.value, sm.alpha_density.value, sm.tau0.value);
  return f0.converged && f1.converged ? 0 : 1;
}
