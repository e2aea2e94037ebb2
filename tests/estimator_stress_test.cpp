// The stress estimator against equilibrium statistical mechanics.
//
// Hydrostatic column (sign convention): an elastic gas (mu = mu_wall = 1) in a
// closed box under gravity g = -|g| y reaches equilibrium (an atmosphere, or
// a dense bed under a thin atmosphere). The y-momentum balance of everything
// above a height y gives sigma_yy(y) = -|g| M_above(y) / W in the time average
// (kinetic plus collisional parts; the estimator's row_hydrostatic_sigma_yy is
// the exact row average of the right-hand side). Checked at a dilute filling
// (kinetic stress dominates) and a dense one (collisional stress dominates),
// row by row, with the estimator's own error bars.
//
// Virial: in an elastic periodic gas without gravity, minus half the trace of
// the total momentum flux averaged over the box equals the virial pressure
// P = (K + (1/2) sum r12 . dp / T) / A (computed here independently from the
// kinetic energy and the raw collision records, as the engine's own
// equation-of-state test does).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "granular/engine.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/scene.hpp"

namespace {

using namespace granular;
using namespace granular::estimators;

Scene elastic_box(double width, double height, int grains, double temperature, std::uint64_t seed) {
  Scene s;
  s.name = "elastic box";
  s.domain = DomainKind::kBox;
  s.sieve = false;
  s.width = width;
  s.height = height;
  s.grains = grains;
  s.mu = 1.0;
  s.mu_wall = 1.0;
  s.collapse_model = CollapseModel::kNone;
  s.init = InitKind::kLattice;
  s.init_spacing = 1.02;
  s.init_temperature = temperature;
  s.seed = seed;
  return s;
}

struct HydroCase {
  const char* name;
  double width, height;
  int grains;
  double temperature;
  double transient, duration, window;  // [time]
  bool collisional_dominates;
};

class Hydrostatic : public ::testing::TestWithParam<HydroCase> {};

TEST_P(Hydrostatic, SigmaYYIsTheWeightAbove) {
  const HydroCase& c = GetParam();
  const Scene scene = elastic_box(c.width, c.height, c.grains, c.temperature, 11);
  Engine engine(scene);
  engine.run({.duration = c.transient});
  const int rows = static_cast<int>(c.height);  // rows of height 1
  auto stress =
      make_estimator("stress", scene, {{"cells", "1," + std::to_string(rows)}, {"window", std::to_string(c.window)}});
  engine.attach(stress.get());
  const RunResult r = engine.run({.duration = c.duration});
  ASSERT_EQ(r.reason, StopReason::kTime);
  const std::vector<NamedArray>& res = stress->results();
  const NamedArray& syy = find_array(res, "row_sigma_yy");
  const NamedArray& hyd = find_array(res, "row_hydrostatic_sigma_yy");
  const NamedArray& d = find_array(res, "row_hydrostatic_residual");
  const NamedArray& derr = find_array(res, "row_hydrostatic_residual_err");
  const NamedArray& conv = find_array(res, "row_hydrostatic_residual_converged");
  const NamedArray& sk = find_array(res, "sigma_kinetic");
  const NamedArray& sc = find_array(res, "sigma_collisional");
  const NamedArray& rho = find_array(res, "density");
  // Rows 0 and 1 hold the floor contacts (centres at y = radius <= 1.15): the
  // floor's impulse acts inside them, so the weight-above form does not apply.
  double chi2 = 0.0, worst = 0.0;
  int n = 0, outside3 = 0, unconverged = 0;
  for (int iy = 2; iy < rows; ++iy) {
    if (!(rho.f64[iy] > 1e-3 * rho.f64[2])) continue;
    const double z = d.f64[iy] / derr.f64[iy];
    chi2 += z * z;
    worst = std::max(worst, std::abs(z));
    if (std::abs(z) > 3) ++outside3;
    if (!conv.i64[iy]) ++unconverged;
    ++n;
  }
  const int bottom = 2;
  const double kin = sk.f64[3 * bottom + 2], col = sc.f64[3 * bottom + 2];
  std::printf(
      "%s: %.0f collisions; bottom row: sigma_yy %.4f (weight above %.4f), kinetic %.4f, collisional %.4f; "
      "residual/error over %d rows: chi2/n = %.2f, max |z| = %.2f, |z| > 3 in %d, unconverged %d\n",
      c.name, static_cast<double>(r.collisions), syy.f64[bottom], hyd.f64[bottom], kin, col, n, chi2 / n, worst,
      outside3, unconverged);
  for (int iy = 2; iy < rows; iy += rows / 8) {
    std::printf("  y = %5.1f: sigma_yy = %9.5f +- %.5f, weight above = %9.5f, residual %+.2e +- %.1e\n", iy + 0.5,
                syy.f64[iy], find_array(res, "row_sigma_yy_err").f64[iy], hyd.f64[iy], d.f64[iy], derr.f64[iy]);
  }
  ASSERT_GT(n, 10);
  // Sign convention: compressive stress is negative and grows with depth.
  EXPECT_LT(syy.f64[bottom], 0.0);
  EXPECT_LT(syy.f64[bottom], syy.f64[bottom + 5]);
  // sigma_yy = -int rho |g| dy within error, row by row.
  EXPECT_LT(chi2 / n, 2.0);
  EXPECT_LT(worst, 5.0);
  EXPECT_LE(outside3, std::max(2, n / 50));
  // A few percent of the bottom weight at most, whatever the errors say.
  EXPECT_NEAR(syy.f64[bottom], hyd.f64[bottom], 0.03 * std::abs(hyd.f64[bottom]));
  if (c.collisional_dominates) {
    EXPECT_GT(std::abs(col), 2.0 * std::abs(kin));
  } else {
    EXPECT_GT(std::abs(kin), 2.0 * std::abs(col));
  }
}

INSTANTIATE_TEST_SUITE_P(Box, Hydrostatic,
                         ::testing::Values(HydroCase{"dilute", 40.0, 200.0, 30, 30.0, 200.0, 8000.0, 10.0, false},
                                           HydroCase{"dense", 30.0, 120.0, 300, 3.0, 50.0, 300.0, 2.0, true}),
                         [](const auto& info) { return std::string(info.param.name); });

// The collisional virial from the raw records: sum over collisions of
// r12 . dp, dp = m (v2' - v2) (minimum image r12 = distance q).
class Virial : public Observer {
 public:
  std::uint32_t wants() const override { return kPairEvents; }
  void on_pair(const PairCollision& c) override { sum += c.distance * dot(c.q, c.v2_after - c.v2_before); }
  double sum = 0.0;
};

TEST(Virial, StressTraceIsTheVirialPressure) {
  Scene s;
  s.name = "periodic gas";
  s.domain = DomainKind::kPeriodic;
  s.sieve = false;
  s.gravity = {0.0, 0.0};
  s.width = 60.0;
  s.height = 52.0;
  s.grains = 600;  // packing fraction 0.60
  s.eps_d = 0.0;
  s.mu = 1.0;
  s.mu_wall = 1.0;
  s.init = InitKind::kLattice;
  s.init_spacing = 1.02;
  s.seed = 4;
  Engine engine(s);
  engine.run({.collisions = 30'000});
  auto stress = make_estimator("stress", s, {{"cells", "6,5"}, {"window", "1"}});
  Virial vir;
  engine.attach(stress.get());
  engine.attach(&vir);
  const double t0 = engine.time();
  const double ke = engine.kinetic_energy();  // conserved (elastic)
  engine.run({.collisions = 400'000});
  const double duration = engine.time() - t0;
  const double area = s.width * s.height;
  const double p_virial = (ke + 0.5 * vir.sum / duration) / area;
  const std::vector<NamedArray>& res = stress->results();
  const NamedArray& flux = find_array(res, "momentum_flux");
  const NamedArray& sig = find_array(res, "sigma");
  const NamedArray& pres = find_array(res, "pressure");
  const NamedArray& perr = find_array(res, "pressure_err");
  double trace = 0.0, p_mean = 0.0, p_err2 = 0.0, sig_trace = 0.0;
  const std::size_t cells = pres.size();
  for (std::size_t c = 0; c < cells; ++c) {
    trace += flux.f64[3 * c] + flux.f64[3 * c + 2];
    sig_trace += sig.f64[3 * c] + sig.f64[3 * c + 2];
    p_mean += pres.f64[c];
    p_err2 += perr.f64[c] * perr.f64[c];
  }
  const double p_flux = 0.5 * trace / static_cast<double>(cells);
  p_mean /= static_cast<double>(cells);
  std::printf(
      "virial pressure %.10f; (1/2) trace of the momentum flux %.10f (relative %.2e); mean of the cells' "
      "-(1/2) tr sigma %.6f +- %.6f (mean flow removed per cell)\n",
      p_virial, p_flux, p_flux / p_virial - 1.0, p_mean, std::sqrt(p_err2) / static_cast<double>(cells));
  // Identical up to rounding: the same sums, grouped by cell.
  EXPECT_NEAR(p_flux / p_virial, 1.0, 1e-10);
  // sigma removes each cell's mean flow (rho u u): the difference is O(cells/N).
  EXPECT_NEAR(-0.5 * sig_trace / static_cast<double>(cells) / p_virial, 1.0, 0.02);
}

}  // namespace
