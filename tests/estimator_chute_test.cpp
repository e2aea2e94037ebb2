// The paper's W = 50 chute in its steady state, the profiles, stress,
// fabric and energy estimators attached at once (one EstimatorSet): the statistical momentum balance of
// Eq. 4 / Fig. 3c with error bars, the sizes of d_y sigma_yy and
// d_x sigma_xy at y = 100, the collision-direction bias and both sides of the
// stress factorisation, and the energy balance of Eq. 7. The run is short
// (2e7 collisions after a 7e6 transient, against the paper's 1e9), so the
// checks are statistical, with the estimators' own error bars; the numbers
// are printed for docs/estimators.md.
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

struct Z {
  double chi2 = 0;
  int n = 0, over3 = 0, unconverged = 0;
  double worst = 0;
  void add(double v, double e, bool converged) {
    if (!std::isfinite(v) || !std::isfinite(e) || e <= 0) return;
    const double z = v / e;
    chi2 += z * z;
    ++n;
    if (std::abs(z) > 3) ++over3;
    worst = std::max(worst, std::abs(z));
    if (!converged) ++unconverged;
  }
};

double slice_mean(const NamedArray& a, std::size_t nx, std::size_t from, std::size_t to, int comps = 1, int comp = 0) {
  double s = 0;
  for (std::size_t ix = from; ix < to; ++ix) s += a.f64[ix * comps + comp];
  (void)nx;
  return s / static_cast<double>(to - from);
}

// fabric's guarded fraction counts what the engine counts: every collision's
// branch weights sum to 1 over the cells of a grid that covers the chute, so
// the raw sums of w and of w [restitution != mu] over all cells and windows
// are the engine's collision count and its Counters::elastic_by_model (to
// the rounding of the weights).
TEST(Chute, FabricGuardedFractionMatchesTheEngineCount) {
  Scene scene = load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/chute-w50-mu0.9-p0.5.toml");
  scene.collapse_model = CollapseModel::kTC;
  scene.tc = 1e-3;
  Engine engine(scene);
  engine.run({.collisions = 200'000});
  EstimatorSet set;
  set.add(make_estimator("fabric", scene, Options{{"window", "0.5"}}));
  engine.attach(&set);
  const Counters before = engine.counters();
  engine.run({.collisions = 200'000});
  const Counters& after = engine.counters();
  const std::vector<NamedArray> st = set.find("fabric")->state();
  double w = 0, guarded = 0;
  for (double x : find_array(st, "collisions").f64) w += x;
  for (double x : find_array(st, "guarded").f64) guarded += x;
  const double n = double(after.collisions - before.collisions),
               e = double(after.elastic_by_model - before.elastic_by_model);
  ASSERT_GT(e, 1000.0);  // tc = 1e-3 guards several percent of the chute's collisions
  EXPECT_NEAR(w, n, 1e-9 * n);
  EXPECT_NEAR(guarded, e, 1e-9 * n);
  // The result: the fraction per cell, between 0 and 1 where collisions happened.
  const NamedArray& f = find_array(set.find("fabric")->results(), "guarded_fraction");
  for (double x : f.f64) {
    if (std::isfinite(x)) {
      EXPECT_GE(x, 0.0);
      EXPECT_LE(x, 1.0);
    }
  }
}

TEST(Chute, SteadyStateBalances) {
  const Scene scene = load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/chute-w50-mu0.9-p0.5.toml");
  Engine engine(scene);
  engine.run({.collisions = 7'000'000});  // steady mass and flow (tests/chute_test.cpp)
  // Cells 2 wide (one diameter) and 4 high; slices at the paper's y = 100.
  const Options opts{{"cells", "25,75"}, {"window", "1"}, {"slices", "100"}, {"slice_width", "20"}};
  EstimatorSet set;
  for (const char* name : {"profiles", "stress", "fabric", "energy"}) set.add(make_estimator(name, scene, opts));
  engine.attach(&set);
  const RunResult run = engine.run({.collisions = 20'000'000});
  ASSERT_EQ(run.reason, StopReason::kCollisions);
  const std::vector<NamedArray>& st = set.find("stress")->results();
  const std::vector<NamedArray>& fb = set.find("fabric")->results();
  const std::vector<NamedArray>& en = set.find("energy")->results();
  const std::vector<NamedArray>& pr = set.find("profiles")->results();
  const Grid& g = set.find("stress")->grid();
  const std::size_t nx = std::size_t(g.nx);
  std::printf("measured %.3g time units (%zu windows)\n", find_array(st, "observed").f64[0],
              static_cast<std::size_t>(find_array(st, "windows").i64[0]));

  // --- Eq. 4: d_k sigma_ik + rho g_i - d_k(rho u_i u_k) = 0 in the bulk of the column.
  const NamedArray& bal = find_array(st, "balance");
  const NamedArray& bal_err = find_array(st, "balance_err");
  const NamedArray& bal_conv = find_array(st, "balance_converged");
  const NamedArray& rho = find_array(pr, "density");
  Z zx, zy;
  for (int iy = 0; iy < g.ny; ++iy) {
    const double y = g.y_centre(iy);
    if (y < 20 || y > 170) continue;  // the dense column, away from the sieve and its top
    // Two cell columns next to each wall are left out: there the stress is no
    // smooth field (the walls' impulses act at the contacts, and the walls
    // order the grains in columns), so finite differences of cell averages do
    // not represent d_k sigma_ik; the exact per-cell identity holds there too
    // (estimator_momentum_test).
    for (int ix = 2; ix + 2 < g.nx; ++ix) {
      const std::size_t c = std::size_t(g.cell(ix, iy));
      if (!(rho.f64[c] > 0.1)) continue;
      zx.add(bal.f64[2 * c], bal_err.f64[2 * c], bal_conv.i64[2 * c]);
      zy.add(bal.f64[2 * c + 1], bal_err.f64[2 * c + 1], bal_conv.i64[2 * c + 1]);
    }
  }
  std::printf(
      "balance (Eq. 4) over %d bulk cells: x: chi2/n %.2f, |z|>3 %d, max %.1f, unconverged %d; "
      "y: chi2/n %.2f, |z|>3 %d, max %.1f, unconverged %d\n",
      zx.n, zx.chi2 / zx.n, zx.over3, zx.worst, zx.unconverged, zy.chi2 / zy.n, zy.over3, zy.worst, zy.unconverged);
  EXPECT_GT(zy.n, 600);
  EXPECT_LT(zy.chi2 / zy.n, 2.0);
  EXPECT_LT(zx.chi2 / zx.n, 2.0);
  EXPECT_LT(zy.over3, zy.n / 20);

  // --- The paper's magnitudes at y = 100 (the slice 90..110), bulk (|x| < 15)
  // and whole width.
  const NamedArray& sdy = find_array(st, "slice_dy_sigma_yy");
  const NamedArray& sdx = find_array(st, "slice_dx_sigma_xy");
  const NamedArray& srg = find_array(st, "slice_rho_g");
  const NamedArray& ssig = find_array(st, "slice_sigma");
  const std::size_t lo = 5, hi = nx - 5;  // |x| < 15
  std::printf("y = 100, |x| < 15: <d_y sigma_yy> = %.4f, <d_x sigma_xy> = %.4f, <rho g_y> = %.4f\n",
              slice_mean(sdy, nx, lo, hi), slice_mean(sdx, nx, lo, hi), slice_mean(srg, nx, lo, hi));
  std::printf("y = 100, all x:   <d_y sigma_yy> = %.4f, <d_x sigma_xy> = %.4f, <rho g_y> = %.4f\n",
              slice_mean(sdy, nx, 0, nx), slice_mean(sdx, nx, 0, nx), slice_mean(srg, nx, 0, nx));
  std::printf("y = 100: sigma_yy(x=0) = %.3f, sigma_xy at x = -23, -13, 0, 13, 23: %.3f %.3f %.3f %.3f %.3f\n",
              ssig.f64[3 * (nx / 2) + 2], ssig.f64[3 * 1 + 1], ssig.f64[3 * 6 + 1], ssig.f64[3 * (nx / 2) + 1],
              ssig.f64[3 * (nx - 7) + 1], ssig.f64[3 * (nx - 2) + 1]);
  // The estimator's own bulk means (columns with centres more than
  // Estimator::kBulkMargin = 5 inside the walls: x = -18 .. 18, ix = 3 .. 21)
  // are exactly these averages, with error bars of their own.
  {
    const std::size_t b0 = 3, b1 = nx - 3;
    const double dy = find_array(st, "slice_bulk_dy_sigma_yy").f64[0];
    const double dx = find_array(st, "slice_bulk_dx_sigma_xy").f64[0];
    const double rg = find_array(st, "slice_bulk_rho_g").f64[0];
    EXPECT_NEAR(dy, slice_mean(sdy, nx, b0, b1), 1e-12 * std::abs(rg));
    EXPECT_NEAR(dx, slice_mean(sdx, nx, b0, b1), 1e-12 * std::abs(rg));
    EXPECT_NEAR(rg, slice_mean(srg, nx, b0, b1), 1e-12 * std::abs(rg));
    EXPECT_NEAR(find_array(st, "slice_bulk_shear_fraction").f64[0], dx / -rg, 1e-12);
    EXPECT_GT(find_array(st, "slice_bulk_dy_sigma_yy_err").f64[0], 0.0);
    const NamedArray& sphi = find_array(pr, "slice_packing_fraction");
    EXPECT_NEAR(find_array(pr, "slice_bulk_packing_fraction").f64[0], slice_mean(sphi, nx, b0, b1), 1e-12);
    std::printf("bulk (|x| < 20) at y = 100: d_y sigma_yy = %.4f +- %.4f, shear fraction %.3f +- %.3f\n", dy,
                find_array(st, "slice_bulk_dy_sigma_yy_err").f64[0], find_array(st, "slice_bulk_shear_fraction").f64[0],
                find_array(st, "slice_bulk_shear_fraction_err").f64[0]);
  }
  // Most of the weight is carried by shear (paper: d_y sigma_yy ~ 0.014).
  const double weight = std::abs(slice_mean(srg, nx, lo, hi));
  EXPECT_LT(std::abs(slice_mean(sdy, nx, lo, hi)), 0.2 * weight);
  EXPECT_GT(std::abs(slice_mean(sdx, nx, lo, hi)), 0.8 * weight);
  // Per row, the side walls carry most of the column's weight.
  {
    const NamedArray& rw = find_array(st, "row_wall_force");
    const NamedArray& rg = find_array(st, "row_rho_g");
    const NamedArray& rdy = find_array(st, "row_dy_sigma_yy");
    const int iy = static_cast<int>((100.0 - g.y0) / g.hy());
    std::printf("row at y = 100: rho g_y = %.4f, wall force = %.4f, d_y sigma_yy = %.4f\n", rg.f64[iy], rw.f64[iy],
                rdy.f64[iy]);
    EXPECT_GT(rw.f64[iy], 0.7 * std::abs(rg.f64[iy]));
  }
  // Sign: the column is compressed; the shear stress is antisymmetric in x
  // (the walls hold the column up).
  EXPECT_LT(ssig.f64[3 * (nx / 2) + 2], 0.0);
  EXPECT_LT(ssig.f64[3 * 1 + 1] * ssig.f64[3 * (nx - 2) + 1], 0.0);

  // --- Collision-direction bias and the factorisation.
  const NamedArray& qq = find_array(fb, "slice_q_q");
  const NamedArray& fs = find_array(fb, "slice_sigma");
  const NamedArray& ff = find_array(fb, "slice_sigma_factorised");
  const NamedArray& fc = find_array(fb, "slice_collision_frequency");
  const NamedArray& vn = find_array(fb, "slice_normal_velocity");
  std::printf(
      "fabric at y = 100, x = -21, 0, +21: <qx qy> = %+.4f %+.4f %+.4f, <qy qy> = %.4f %.4f %.4f, "
      "f_c = %.3f %.3f %.3f, <(v1-v2).q> = %.3f %.3f %.3f\n",
      qq.f64[3 * 2 + 1], qq.f64[3 * (nx / 2) + 1], qq.f64[3 * (nx - 3) + 1], qq.f64[3 * 2 + 2],
      qq.f64[3 * (nx / 2) + 2], qq.f64[3 * (nx - 3) + 2], fc.f64[2], fc.f64[nx / 2], fc.f64[nx - 3], vn.f64[2],
      vn.f64[nx / 2], vn.f64[nx - 3]);
  double num = 0, den = 0;
  for (std::size_t ix = 0; ix < nx; ++ix) {
    for (int k = 0; k < 3; ++k) {
      num += std::pow(fs.f64[3 * ix + k] - ff.f64[3 * ix + k], 2);
      den += std::pow(fs.f64[3 * ix + k], 2);
    }
  }
  std::printf(
      "factorisation at y = 100: sigma_xy(x=-21) direct %.4f factorised %.4f; sigma_yy(0) direct %.4f "
      "factorised %.4f; rms(direct - factorised)/rms(direct) = %.3f\n",
      fs.f64[3 * 2 + 1], ff.f64[3 * 2 + 1], fs.f64[3 * (nx / 2) + 2], ff.f64[3 * (nx / 2) + 2], std::sqrt(num / den));
  EXPECT_LT(std::sqrt(num / den), 0.3);  // the paper: the factorisation holds well
  // The fabric's direct sigma is the stress estimator's collisional part.
  const NamedArray& sc = find_array(st, "sigma_collisional");
  const NamedArray& fsig = find_array(fb, "sigma");
  double dmax = 0, smax = 0;
  for (std::size_t k = 0; k < sc.size(); ++k) {
    dmax = std::max(dmax, std::abs(sc.f64[k] - fsig.f64[k]));
    smax = std::max(smax, std::abs(sc.f64[k]));
  }
  EXPECT_LT(dmax, 1e-12 * smax);

  // --- Eq. 7 in the bulk: -div Q + rho g.u + div(sigma.u) + I (- div(e u)) = 0.
  const NamedArray& e7 = find_array(en, "eq7_residual");
  const NamedArray& e7e = find_array(en, "eq7_residual_err");
  const NamedArray& e7c = find_array(en, "eq7_residual_converged");
  const NamedArray& dis = find_array(en, "dissipation");
  Z ze;
  double imean = 0;
  int icount = 0;
  for (int iy = 0; iy < g.ny; ++iy) {
    const double y = g.y_centre(iy);
    if (y < 20 || y > 170) continue;
    for (int ix = 2; ix + 2 < g.nx; ++ix) {
      const std::size_t c = std::size_t(g.cell(ix, iy));
      if (!(rho.f64[c] > 0.1)) continue;
      ze.add(e7.f64[c], e7e.f64[c], e7c.i64[c]);
      imean += dis.f64[c];
      ++icount;
    }
  }
  std::printf("Eq. 7 residual over %d bulk cells: chi2/n %.2f, |z|>3 %d, max %.1f, unconverged %d; mean I = %.4f\n",
              ze.n, ze.chi2 / ze.n, ze.over3, ze.worst, ze.unconverged, imean / icount);
  EXPECT_LT(ze.chi2 / ze.n, 2.0);
  const NamedArray& qx = find_array(en, "slice_heat_flux_collisional");
  const NamedArray& fo = find_array(en, "slice_fourier_paper");
  std::printf(
      "Fig. 3d at y = 100, x = -21, -11, +11, +21: Q_x = %.3f %.3f %.3f %.3f, -rho nu d_x T = %.3f %.3f "
      "%.3f %.3f\n",
      qx.f64[2 * 2], qx.f64[2 * 7], qx.f64[2 * (nx - 8)], qx.f64[2 * (nx - 3)], fo.f64[2 * 2], fo.f64[2 * 7],
      fo.f64[2 * (nx - 8)], fo.f64[2 * (nx - 3)]);
}

}  // namespace
