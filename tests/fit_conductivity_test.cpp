// Conductivity fit: Q = -kappa dT/dx with errors in both variables
// recovers a known kappa with the stated coverage, agrees with the profiled
// (effective-variance) chi-square, and the cell-by-cell comparison with
// rho f_c finds where the relation holds and where it fails. Fixed seeds.
#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>

#include "granular/fit/conductivity.hpp"

namespace gf = granular::fit;

namespace {

double normal(std::mt19937_64& rng) {  // Box–Muller on our own uniforms
  auto u = [&] { return (static_cast<double>(rng() >> 11) + 0.5) * 0x1.0p-53; };
  return std::sqrt(-2.0 * std::log(u())) * std::cos(2.0 * M_PI * u());
}

// A chute profile: T(x) peaked at the walls like Fig. 1c, dT/dx odd in x.
// Cells at x in (-W/2, W/2); rho f_c varies across the chute.
std::vector<gf::ConductivityCell> make_cells(std::size_t n, double kappa_scale, std::mt19937_64& rng,
                                             double noise = 1.0, bool kappa_is_rho_fc = true,
                                             double wall_factor = 1.0) {
  std::vector<gf::ConductivityCell> cells(n);
  const double half = 25.0;
  for (std::size_t i = 0; i < n; ++i) {
    auto& c = cells[i];
    c.x = -half + (static_cast<double>(i) + 0.5) * 2.0 * half / static_cast<double>(n);
    const double g_true = 0.02 * c.x / half + 0.05 * std::pow(c.x / half, 5);
    const double rho_fc = 2.0 + 0.5 * std::cos(M_PI * c.x / (2.0 * half));
    const double kappa = (kappa_is_rho_fc ? rho_fc : 1.0) * kappa_scale * (std::abs(c.x) > 20.0 ? wall_factor : 1.0);
    const double q_true = -kappa * g_true;
    c.grad_t_err = 0.002 * noise;
    c.q_err = 0.004 * noise + 0.02 * std::abs(q_true) * noise;
    c.grad_t = g_true + c.grad_t_err * normal(rng);
    c.q = q_true + c.q_err * normal(rng);
    c.rho_fc_err = 0.02 * rho_fc;
    c.rho_fc = rho_fc + c.rho_fc_err * normal(rng);
  }
  return cells;
}

// The profiled chi2(kappa) = sum (Q + kappa g)^2 / (sQ^2 + kappa^2 sg^2),
// minimised by golden section: an independent check of the Ceres problem.
double effective_variance_minimum(const std::vector<gf::ConductivityCell>& cells, double lo, double hi,
                                  double* chi2_min) {
  auto chi2 = [&](double k) {
    double s = 0;
    for (const auto& c : cells) {
      const double r = c.q + k * c.grad_t;
      s += r * r / (c.q_err * c.q_err + k * k * c.grad_t_err * c.grad_t_err);
    }
    return s;
  };
  const double phi = 0.5 * (std::sqrt(5.0) - 1.0);
  double a = lo, b = hi;
  for (int i = 0; i < 200; ++i) {
    const double c = b - phi * (b - a), d = a + phi * (b - a);
    if (chi2(c) < chi2(d))
      b = d;
    else
      a = c;
  }
  *chi2_min = chi2(0.5 * (a + b));
  return 0.5 * (a + b);
}

}  // namespace

TEST(Conductivity, LinearFluxWithNoiseRecoversKappa) {
  std::mt19937_64 rng(1);
  const auto cells = make_cells(50, 3.0, rng, 1.0, false);  // uniform kappa = 3
  gf::ConductivityOptions o;
  const auto f = gf::fit_conductivity(cells, o);
  ASSERT_TRUE(f.converged) << f.message;
  // Any one data set misses a 90% interval with probability 0.1 (the coverage
  // test below checks that rate); here: within 3 sigma, and the bootstrap
  // over cells agrees with the covariance error.
  EXPECT_NEAR(f.kappa.slope.value, 3.0, 3.0 * f.kappa.slope.sigma) << f.report();
  EXPECT_NEAR(f.kappa.slope_bootstrap.sigma, f.kappa.slope.sigma, 0.3 * f.kappa.slope.sigma) << f.report();
  EXPECT_TRUE(f.kappa.slope_bootstrap.has_interval());
  EXPECT_EQ(f.kappa.cells, 50u);
  EXPECT_EQ(f.kappa.ndf, 49);
  EXPECT_GT(f.kappa.p_value, 0.001);
  EXPECT_EQ(f.kappa.slope.level, 0.9);
  // Same minimum as the profiled effective-variance chi2.
  double chi2 = 0;
  const double k = effective_variance_minimum(cells, 0.5, 10.0, &chi2);
  EXPECT_NEAR(f.kappa.slope.value, k, 1e-7 * k);
  EXPECT_NEAR(f.kappa.chi2, chi2, 1e-6 * chi2);
}

TEST(Conductivity, ErrorsInBothVariablesAreNeededAndCoverageHolds) {
  // 200 data sets, nominal 90%: inside ~ Binomial(200, 0.9), sd 4.2; accept
  // 3 sd (167..193). Large regressor noise: ordinary weighted least squares
  // (regressor errors ignored) is attenuated, the fit here is not.
  std::mt19937_64 rng(2);
  gf::ConductivityOptions o;
  o.bootstrap_replicates = 0;
  int inside = 0;
  double mean_eiv = 0, mean_wls = 0;
  for (int d = 0; d < 200; ++d) {
    auto cells = make_cells(40, 3.0, rng, 3.0, false);
    const auto f = gf::fit_conductivity(cells, o);
    ASSERT_TRUE(f.converged) << f.message;
    inside += f.kappa.slope.contains(3.0);
    mean_eiv += f.kappa.slope.value / 200;
    for (auto& c : cells) c.grad_t_err = 0.0;  // pretend the gradient is exact
    mean_wls += gf::fit_conductivity(cells, o).kappa.slope.value / 200;
  }
  EXPECT_GE(inside, 167);
  EXPECT_LE(inside, 193);
  EXPECT_NEAR(mean_eiv, 3.0, 0.03);
  EXPECT_LT(mean_wls, 3.0 - 0.1);
}

TEST(Conductivity, CellByCellComparisonWithRhoFc) {
  // kappa = rho f_c everywhere: c ~ 1, every resolved cell holds.
  {
    std::mt19937_64 rng(3);
    const auto cells = make_cells(50, 1.0, rng);
    const auto f = gf::fit_conductivity(cells);
    ASSERT_TRUE(f.ratio.converged) << f.ratio.message;
    EXPECT_TRUE(f.ratio.slope.contains(1.0)) << f.report();
    // At 2 sigma 4.55% of true cells fail by chance: Binomial(~40, 0.0455)
    // exceeds 6 with probability 0.3%.
    EXPECT_LE(f.cells_fail, 6u) << f.summary;
    EXPECT_GE(f.cells_hold, 30u) << f.summary;
    EXPECT_GT(f.cells_unresolved, 0u) << "the centre, where dT/dx -> 0";
    for (const auto& c : f.cells) {
      if (c.verdict == gf::CellVerdict::unresolved) {
        EXPECT_LT(std::abs(c.x), 10.0);
      }
    }
  }
  // kappa = 2 rho f_c near the walls (|x| > 20): those cells fail.
  {
    std::mt19937_64 rng(4);
    const auto cells = make_cells(50, 1.0, rng, 1.0, true, 2.0);
    const auto f = gf::fit_conductivity(cells);
    std::size_t wall_fail = 0, wall = 0, bulk_fail = 0;
    for (const auto& c : f.cells) {
      if (std::abs(c.x) > 20.0) {
        ++wall;
        wall_fail += c.verdict == gf::CellVerdict::fails;
        EXPECT_NEAR(c.ratio, 2.0, 5.0 * c.ratio_err);
      } else {
        bulk_fail += c.verdict == gf::CellVerdict::fails;
      }
    }
    EXPECT_EQ(wall_fail, wall) << f.summary;
    EXPECT_LE(bulk_fail, 6u) << f.summary;
    EXPECT_NE(f.summary.find("fails at x in"), std::string::npos) << f.summary;
    EXPECT_LT(f.ratio.p_value, 1e-3) << "a single c cannot describe it";
    // The window excludes the walls: then c ~ 1 again.
    gf::ConductivityOptions o;
    o.x_lo = -20.0;
    o.x_hi = 20.0;
    const auto w = gf::fit_conductivity(cells, o);
    EXPECT_TRUE(w.ratio.slope.contains(1.0)) << w.report();
    EXPECT_LE(w.x_hi, 20.0);
    for (const auto& c : w.cells) {
      if (std::abs(c.x) > 20.0) {
        EXPECT_EQ(c.verdict, gf::CellVerdict::outside_window);
      }
    }
  }
}

TEST(Conductivity, BadInputThrowsDegenerateReports) {
  std::mt19937_64 rng(5);
  auto cells = make_cells(10, 1.0, rng);
  cells[3].q_err = 0.0;
  EXPECT_THROW(gf::fit_conductivity(cells), std::invalid_argument);
  cells = make_cells(10, 1.0, rng);
  gf::ConductivityOptions o;
  o.level = 0.0;
  EXPECT_THROW(gf::fit_conductivity(cells, o), std::invalid_argument);
  for (auto& c : cells) c.grad_t = 0.0;
  const auto f = gf::fit_conductivity(cells);
  EXPECT_FALSE(f.converged);
  EXPECT_FALSE(f.message.empty());
  std::vector<gf::ConductivityCell> one(1, cells[0]);
  EXPECT_FALSE(gf::fit_conductivity(one).converged);
}
