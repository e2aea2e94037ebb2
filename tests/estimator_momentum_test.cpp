// Momentum and energy balance per cell on the paper's W = 50 chute.
//
// Exact identity (docs/estimators.md): over any time window, for every cell,
//   P_C(end) - P_C(start) = momentum carried in across the faces by grains
//                         + momentum carried in by branch vectors crossing them
//                         + m g (time integral of the cell's mass)
//                         + wall and sieve impulses + injected - escaped,
// and likewise for the kinetic energy. The cell contents at the two ends are
// taken from engine snapshots (not from the estimator), so the test checks the
// whole chain: flight splitting, face crossings, branch walks, point events.
//
// Statistical balance (paper Eq. 4, Fig. 3c): in the steady state,
// d_x sigma_xy + d_y sigma_yy + rho g_y = 0 within error bars.
#include <gtest/gtest.h>

#include <algorithm>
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

Scene chute() { return load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/chute-w50-mu0.9-p0.5.toml"); }

// Momentum (x, y) and kinetic energy of the grains whose centres lie in each cell.
struct Contents {
  std::vector<double> px, py, e;
};

Contents contents(const Snapshot& s, const Grid& g) {
  Contents c;
  c.px.assign(std::size_t(g.cells()), 0.0);
  c.py = c.px;
  c.e = c.px;
  for (std::size_t i = 0; i < s.r.size(); ++i) {
    const int ix = static_cast<int>(std::floor((s.r[i].x - g.x0) / g.hx()));
    const int iy = static_cast<int>(std::floor((s.r[i].y - g.y0) / g.hy()));
    if (ix < 0 || ix >= g.nx || iy < 0 || iy >= g.ny) continue;
    const std::size_t k = std::size_t(g.cell(ix, iy));
    c.px[k] += s.mass[i] * s.v[i].x;
    c.py[k] += s.mass[i] * s.v[i].y;
    c.e[k] += 0.5 * s.mass[i] * norm2(s.v[i]);
  }
  return c;
}

TEST(MomentumIdentity, ExactPerCellOnTheW50Chute) {
  const Scene scene = chute();
  Engine engine(scene);
  engine.run({.collisions = 2'000'000});  // flowing, escapes and injections under way
  EstimatorSet set;
  const Options opts{{"window", "1"}, {"cells", "25,150"}};  // cells of 2 x 2
  Estimator& stress = set.add(make_estimator("stress", scene, opts));
  Estimator& energy = set.add(make_estimator("energy", scene, opts));
  engine.attach(&set);
  const Snapshot a = engine.snapshot();
  engine.run({.duration = 2.5});
  engine.run({.duration = 2.5});  // two run() calls: windows and chunks do not matter
  const Snapshot b = engine.snapshot();
  const Grid& g = stress.grid();
  const Contents ca = contents(a, g), cb = contents(b, g);
  const double area_time = g.cell_area() * (b.time - a.time);
  const std::vector<NamedArray> sv = stress.values(), ev = energy.values();
  const NamedArray& rate = find_array(sv, "momentum_rate");
  const NamedArray& in_kin = find_array(sv, "inflow_kinetic");
  const NamedArray& in_coll = find_array(sv, "inflow_collisional");
  const NamedArray& erate = find_array(ev, "energy_rate");
  EXPECT_NEAR(find_array(sv, "observed").f64[0], b.time - a.time, 1e-9);
  double worst = 0, scale = 0, eworst = 0, escale = 0;
  std::size_t active = 0;
  for (std::size_t k = 0; k < std::size_t(g.cells()); ++k) {
    for (int d = 0; d < 2; ++d) {
      const double dp = d == 0 ? cb.px[k] - ca.px[k] : cb.py[k] - ca.py[k];
      const double predicted = rate.f64[2 * k + d] * area_time;
      worst = std::max(worst, std::abs(dp - predicted));
      scale = std::max(scale, (std::abs(in_kin.f64[2 * k + d]) + std::abs(in_coll.f64[2 * k + d])) * area_time);
    }
    const double de = cb.e[k] - ca.e[k];
    eworst = std::max(eworst, std::abs(de - erate.f64[k] * area_time));
    escale = std::max(escale, std::abs(cb.e[k]) + std::abs(ca.e[k]));
    if (std::abs(in_coll.f64[2 * k + 1]) > 0) ++active;
  }
  std::printf(
      "momentum identity: max |dP - sum of terms| = %.3e, largest inflow per cell %.3e: relative %.2e "
      "(%zu cells with collisional transfer)\n",
      worst, scale, worst / scale, active);
  std::printf("energy identity:   max |dE - sum of terms| = %.3e, largest cell energy %.3e: relative %.2e\n", eworst,
              escale, eworst / escale);
  EXPECT_GT(active, 1000u);
  EXPECT_LT(worst / scale, 1e-10);
  EXPECT_LT(eworst / escale, 1e-10);
}

}  // namespace
