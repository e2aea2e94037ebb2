// Resting grains (Scene::rest, docs/physics.md "Grains at rest"): the contact
// geometry, piles on a closed floor and in a box that come to rest (stop
// reason at_rest) with no overlap and zero kinetic energy, energy accounted
// for (kinetic + potential + dissipated + removed - added), a grain dropped
// on a resting pile that wakes it, the resting network's force balance (the
// floor carries the column's weight), checkpoints, the stall detector, and
// `granular run --until-rest`. Every run is bounded by an event limit.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "../libgranular/src/rest.hpp"
#include "cli_test_util.hpp"
#include "rest_test_util.hpp"
#include "granular/checkpoint.hpp"
#include "granular/granular.hpp"

namespace {

using namespace granular;
namespace fs = std::filesystem;

const std::string kBox = std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/box-inelastic.toml";
const std::string kChute = std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/chute-w50-mu0.9-p0.5.toml";
constexpr double kInf = std::numeric_limits<double>::infinity();

fs::path temp_path(const std::string& name) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return fs::temp_directory_path() / ("granular-rest-" + std::to_string(getpid()) + "-" + info->name() + "-" + name);
}

// Smallest centre distance minus (r_i + r_j) over all pairs (O(N^2), small N).
double min_gap(const Snapshot& s) {
  double best = kInf;
  for (std::size_t i = 0; i < s.r.size(); ++i) {
    for (std::size_t j = i + 1; j < s.r.size(); ++j) {
      best = std::min(best, std::sqrt(norm2(s.r[j] - s.r[i])) - (s.radius[i] + s.radius[j]));
    }
  }
  return best;
}

// Gravity (0, -g): potential energy sum m g y.
double potential(const Snapshot& s, double g) {
  double e = 0;
  for (std::size_t i = 0; i < s.r.size(); ++i) e += s.mass[i] * g * s.r[i].y;
  return e;
}

// The shipped chute with a closed floor (the sieve reflects every grain),
// narrower and with fewer grains so that it rests within seconds.
Scene closed_chute(int grains, double width) {
  Scene s = set_scene_keys(load_scene(kChute),
                           {"sieve.p=1", "rest.enabled=true", "grains.count=" + std::to_string(grains),
                            "domain.width=" + std::to_string(width), "domain.height=120", "injection.height=110"});
  return s;
}

RunResult run_to_rest(Engine& e, std::uint64_t max_events) {
  RunLimits lim;
  lim.events = max_events;
  lim.until_rest = true;
  return e.run(lim);
}

// --- the keys and the geometry ---------------------------------------------------

TEST(RestScene, KeysHaveDefaultsAndAreChecked) {
  const Scene d = parse_scene("", "t.toml");
  EXPECT_FALSE(d.rest);
  EXPECT_EQ(d.rest_v_sleep, 0.1);
  EXPECT_EQ(d.rest_t_sleep, 0.0);
  EXPECT_EQ(d.rest_v_wake, 0.5);
  EXPECT_EQ(d.rest_gap, 1e-4);
  EXPECT_EQ(d.rest_v_elastic, 0.01);
  EXPECT_EQ(d.rest_v_min, 1e-3);
  const Scene s = parse_scene(
      "[rest]\nenabled = true\nv_sleep = 0.02\nt_sleep = 0.5\nv_wake = 0.3\ngap = 1e-5\nv_elastic = 0.005\nv_min = "
      "1e-4\n",
      "t.toml");
  EXPECT_TRUE(s.rest);
  EXPECT_EQ(s.rest_v_sleep, 0.02);
  EXPECT_EQ(s.rest_t_sleep, 0.5);
  EXPECT_EQ(s.rest_v_wake, 0.3);
  EXPECT_EQ(s.rest_gap, 1e-5);
  EXPECT_EQ(s.rest_v_elastic, 0.005);
  EXPECT_EQ(s.rest_v_min, 1e-4);
  auto message = [](const std::string& text) {
    try {
      parse_scene(text, "t.toml");
    } catch (const SceneError& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(message("[rest]\nv_sleep = 0\n").find("t.toml: rest.v_sleep = 0: must be > 0"), std::string::npos);
  EXPECT_NE(message("[rest]\nv_wake = 0.01\n").find("rest.v_wake = 0.01: must be >= rest.v_sleep"), std::string::npos);
  EXPECT_NE(message("[rest]\ngap = 0.5\n").find("rest.gap = 0.5"), std::string::npos);
  EXPECT_NE(message("[rest]\nv_min = 0\n").find("rest.v_min = 0: must be > 0"), std::string::npos);
  EXPECT_NE(message("[rest]\nv_min = 0.2\n").find("rest.v_min = 0.2: must be <= rest.v_sleep"), std::string::npos);
  EXPECT_NE(message("[rest]\nv_elastic = -1\n").find("rest.v_elastic = -1"), std::string::npos);
  EXPECT_NE(message("[rest]\nenabled = true\n[domain]\nkind = \"periodic\"\nheight = 50\ngravity = [0.0, 0.0]\n")
                .find("rest.enabled = true: grains can rest only under gravity"),
            std::string::npos);
  EXPECT_NE(message("[rest]\nsleep = 1\n").find("rest.sleep"), std::string::npos);
}

// Separation^2 - sig^2 of a grain at p0 relative to the obstacle's centre...
double contact_f(double px, double py, double vx, double vy, double gx, double gy, double sig, double t) {
  const double dx = px - vx * t - 0.5 * gx * t * t, dy = py - vy * t - 0.5 * gy * t * t;
  return dx * dx + dy * dy - sig * sig;
}

TEST(RestGeometry, ContactTimeOfAFallingGrainWithAFixedOne) {
  using detail::obstacle_contact_time;
  // Dropped from rest 3 above contact, straight onto the obstacle: y0 - t^2 / 2 = 2
  // with y0 = 5 (the obstacle at the origin, sig = 2): t = sqrt(6), in closed form.
  const double t = obstacle_contact_time(0.0, -5.0, 0.0, 0.0, 0.0, -1.0, 2.0, kInf);
  EXPECT_NEAR(t, std::sqrt(6.0), 1e-14);
  EXPECT_GT(contact_f(0.0, -5.0, 0.0, 0.0, 0.0, -1.0, 2.0, t), 0.0);  // never overlapping
  // A grain thrown sideways over it, off centre: the first root of the quartic
  // agrees with a fine scan of f for its first sign change.
  const double px = 1.5, py = -4.0, vx = 0.7, vy = 0.3;
  const double tc = obstacle_contact_time(px, py, vx, vy, 0.0, -1.0, 2.0, kInf);
  double scan = kInf;
  for (int k = 1; k < 4000000; ++k) {
    const double tt = 1e-6 * k;
    if (contact_f(px, py, vx, vy, 0.0, -1.0, 2.0, tt) <= 0.0) {
      scan = tt;
      break;
    }
  }
  ASSERT_LT(scan, kInf);
  EXPECT_NEAR(tc, scan, 1e-6);
  // Passing beside it: never.
  EXPECT_EQ(obstacle_contact_time(5.0, -5.0, 0.0, 0.0, 0.0, -1.0, 2.0, kInf), kInf);
  // Beyond tmax: never.
  EXPECT_EQ(obstacle_contact_time(0.0, -5.0, 0.0, 0.0, 0.0, -1.0, 2.0, 2.0), kInf);
  // At rest on top of it, pressed in by gravity: now.
  EXPECT_EQ(obstacle_contact_time(0.0, -2.0, 0.0, 0.0, 0.0, -1.0, 2.0, kInf), 0.0);
  // At rest on the side of it at the same height: gravity does not press it in, never.
  EXPECT_EQ(obstacle_contact_time(2.0, 0.0, 0.0, 0.0, 0.0, -1.0, 2.0, kInf), kInf);
  // Leaving the top upwards at speed 0.1: back when y returns, 2 v / g = 0.2.
  EXPECT_NEAR(obstacle_contact_time(0.0, -2.0, 0.0, 0.1, 0.0, -1.0, 2.0, kInf), 0.2, 1e-12);
}

TEST(RestGeometry, FrictionlessSupportCone) {
  using detail::SupportCone;
  const double s = std::sqrt(0.5);
  {  // the floor alone
    SupportCone c(0.0, 1.0);
    c.add(0.0, 1.0);
    EXPECT_TRUE(c.holds());
  }
  {  // one grain, off centre: rolls off
    SupportCone c(0.0, 1.0);
    c.add(0.2, std::sqrt(1 - 0.04));
    EXPECT_FALSE(c.holds());
  }
  {  // a pocket of two grains at 45 degrees either side
    SupportCone c(0.0, 1.0);
    c.add(s, s);
    c.add(-s, s);
    EXPECT_TRUE(c.holds());
  }
  {  // a wall on the left and a grain below-left: the weight is not held
    SupportCone c(0.0, 1.0);
    c.add(1.0, 0.0);
    c.add(s, s);
    EXPECT_FALSE(c.holds());
  }
  {  // a wall on the left and a grain below-right: held
    SupportCone c(0.0, 1.0);
    c.add(1.0, 0.0);
    c.add(-s, s);
    EXPECT_TRUE(c.holds());
  }
}

// --- piles that come to rest -----------------------------------------------------

TEST(Rest, ClosedFloorChuteFillsAndComesToRest) {
  const Scene s = closed_chute(300, 20.0);
  Engine e(s);
  const Snapshot s0 = e.snapshot();
  const double e0 = e.kinetic_energy() + potential(s0, 1.0);
  const RunResult r = run_to_rest(e, 30'000'000);
  ASSERT_EQ(r.reason, StopReason::kAtRest) << stop_reason_name(r.reason) << ": " << r.message;
  EXPECT_EQ(e.resting_grains(), 300u);
  EXPECT_EQ(e.kinetic_energy(), 0.0);  // exactly: every velocity is 0
  const Snapshot s1 = e.snapshot();
  EXPECT_GT(min_gap(s1), -2e-10);  // no overlap beyond 1e-10 d (d = 2)
  for (std::size_t i = 0; i < s1.r.size(); ++i) EXPECT_GE(s1.r[i].y, s1.radius[i] - 1e-10);
  // Energy: kinetic + potential at the start = potential now + dissipated +
  // removed by sleeping - added by the smallest rebound, up to rounding.
  const Counters& c = e.counters();
  const double e1 = potential(s1, 1.0) + c.energy_dissipated + c.energy_removed_by_rest - c.energy_added_by_rest;
  EXPECT_NEAR(e1, e0, 1e-9 * e0);
  EXPECT_GT(c.rest_sleeps, 0u);
  // Each sleep removes less than m v_wake^2 / 2 (a calm grain is slower than v_wake).
  EXPECT_LT(c.energy_removed_by_rest, static_cast<double>(c.rest_sleeps) * 0.5 * s.rest_v_wake * s.rest_v_wake);
  // Resting again does nothing: the state stays, bit for bit.
  const std::uint64_t h = e.state_hash();
  EXPECT_EQ(run_to_rest(e, 1000).reason, StopReason::kAtRest);
  EXPECT_EQ(e.state_hash(), h);
}

TEST(Rest, ShippedBoxComesToRestInsteadOfCollapsing) {
  Scene s = load_scene(kBox);
  {  // as shipped: it never settles (collapse or stall, docs/extremes.md)
    Engine e(s);
    RunLimits lim;
    lim.events = 20'000'000;
    const StopReason r = e.run(lim).reason;
    EXPECT_TRUE(r == StopReason::kCollapse || r == StopReason::kStalled) << stop_reason_name(r);
  }
  s = set_scene_keys(s, {"rest.enabled=true"});
  Engine e(s);
  const RunResult r = run_to_rest(e, 20'000'000);
  ASSERT_EQ(r.reason, StopReason::kAtRest) << stop_reason_name(r.reason) << ": " << r.message;
  EXPECT_EQ(e.kinetic_energy(), 0.0);
  EXPECT_GT(min_gap(e.snapshot()), -2e-10);
}

TEST(Rest, DroppedGrainWakesThePileWhichSettlesAgain) {
  // A pile of 60 grains in a box, one more grain 2000 radii above it, at rest:
  // it lands after about sqrt(2 * 1990) ~ 63 time units, after the pile rests.
  // Diameters 1.9 to 2.02: in a monodisperse pile a grain falling into a slot
  // bounces between two fixed grains at zero gap (next test).
  const Scene s = granular::test::pile_box(2100, 61);
  std::vector<GrainState> grains = granular::test::loose_pile();
  grains.push_back({{0.7, 2000.0}, {0.0, 0.0}, 2.0});
  Engine e(s, grains);
  bool pile_rested = false;
  RunLimits lim;
  lim.events = 500;
  while (e.time() < 60.0 && !pile_rested) {
    e.run(lim);
    pile_rested = e.resting_grains() == 60;
  }
  ASSERT_TRUE(pile_rested) << "at t = " << e.time() << " " << e.resting_grains() << " rest";
  ASSERT_FALSE(e.resting(60));
  const Counters before = e.counters();
  const RunResult r = run_to_rest(e, 20'000'000);
  ASSERT_EQ(r.reason, StopReason::kAtRest) << stop_reason_name(r.reason) << ": " << r.message;
  EXPECT_EQ(e.resting_grains(), 61u);
  const Counters& after = e.counters();
  EXPECT_GT(after.rest_wakes, before.rest_wakes);
  EXPECT_GT(after.rest_sleeps, before.rest_sleeps + 1);  // more than the dropped grain itself
  EXPECT_GT(min_gap(e.snapshot()), -2e-10);
  EXPECT_EQ(e.kinetic_energy(), 0.0);
}

// Counts the bounces off resting grains with restitution 0: the wedge rule
// (a grain in a slot exactly one diameter wide, docs/physics.md).
struct WedgeCount : Observer {
  int wedges = 0;
  std::uint32_t wants() const override { return kPairEvents; }
  void on_pair(const PairCollision& c) override {
    wedges += c.restitution == 0.0 && c.v2_before.x == 0.0 && c.v2_before.y == 0.0;
  }
};

TEST(Rest, MonodispersePileWithSlotsOneDiameterWideComesToRest) {
  // The pile of DroppedGrainWakesThePileWhichSettlesAgain with every diameter
  // 2: its floor row settles with slots exactly one diameter wide between
  // resting grains, and a grain that falls into one touches both at zero gap
  // (without the wedge rule it bounced between them at one instant until the
  // collapse detector stopped the run, at t = 102.6). With it the grain stops
  // along the slot and rests; the run ends at_rest with no overlap.
  const Scene s = granular::test::pile_box(2100, 61);
  std::vector<GrainState> grains = granular::test::loose_pile(true);
  grains.push_back({{0.7, 2000.0}, {0.0, 0.0}, 2.0});
  Engine e(s, grains);
  WedgeCount w;
  e.attach(&w);
  const RunResult r = run_to_rest(e, 20'000'000);
  std::printf("monodisperse pile: %s at t = %g after %llu collisions, %d wedge stops\n", stop_reason_name(r.reason),
              r.time, static_cast<unsigned long long>(r.collisions), w.wedges);
  ASSERT_EQ(r.reason, StopReason::kAtRest) << r.message;
  EXPECT_GE(w.wedges, 1) << "the slot was not met: the test no longer covers the wedge rule";
  EXPECT_EQ(e.resting_grains(), 61u);
  EXPECT_GT(min_gap(e.snapshot()), -2e-10);
  EXPECT_EQ(e.kinetic_energy(), 0.0);
}

// Non-negative least squares (Lawson & Hanson 1974, ch. 23): min |A x - b|, x >= 0.
Eigen::VectorXd nnls(const Eigen::MatrixXd& A, const Eigen::VectorXd& b) {
  const Eigen::Index n = A.cols();
  Eigen::VectorXd x = Eigen::VectorXd::Zero(n);
  std::vector<bool> passive(static_cast<std::size_t>(n), false);
  for (int outer = 0; outer < 3 * n + 10; ++outer) {
    const Eigen::VectorXd w = A.transpose() * (b - A * x);
    Eigen::Index best = -1;
    double wmax = 1e-12 * (1.0 + b.norm());
    for (Eigen::Index k = 0; k < n; ++k) {
      if (!passive[static_cast<std::size_t>(k)] && w[k] > wmax) {
        wmax = w[k];
        best = k;
      }
    }
    if (best < 0) break;
    passive[static_cast<std::size_t>(best)] = true;
    for (int inner = 0; inner < 3 * n + 10; ++inner) {
      std::vector<Eigen::Index> idx;
      for (Eigen::Index k = 0; k < n; ++k) {
        if (passive[static_cast<std::size_t>(k)]) idx.push_back(k);
      }
      Eigen::MatrixXd Ap(A.rows(), static_cast<Eigen::Index>(idx.size()));
      for (std::size_t k = 0; k < idx.size(); ++k) Ap.col(static_cast<Eigen::Index>(k)) = A.col(idx[k]);
      const Eigen::VectorXd z = Ap.colPivHouseholderQr().solve(b);
      bool feasible = true;
      for (Eigen::Index k = 0; k < z.size(); ++k) feasible = feasible && z[k] > 0;
      if (feasible) {
        x.setZero();
        for (std::size_t k = 0; k < idx.size(); ++k) x[idx[k]] = z[static_cast<Eigen::Index>(k)];
        break;
      }
      double alpha = 1.0;
      for (std::size_t k = 0; k < idx.size(); ++k) {
        const double zk = z[static_cast<Eigen::Index>(k)];
        if (zk <= 0) alpha = std::min(alpha, x[idx[k]] / (x[idx[k]] - zk));
      }
      for (std::size_t k = 0; k < idx.size(); ++k) {
        const Eigen::Index j = idx[k];
        x[j] += alpha * (z[static_cast<Eigen::Index>(k)] - x[j]);
        if (x[j] <= 1e-15) {
          x[j] = 0;
          passive[static_cast<std::size_t>(j)] = false;
        }
      }
    }
  }
  return x;
}

// The frictionless force balance of a resting network: every contact (grain
// pairs and grain-face pairs of a box within `gap`) carries a force f_c >= 0
// along its normal, with sum_c f_c n_c = m g u on every grain (u = up, g = 1
// downward). Solved by non-negative least squares (independent of the
// engine); `res` = A f - b, two rows per grain (x, y).
struct ForceBalance {
  struct Contact {
    std::size_t i, j;  // j == n: a face
    double nx, ny;     // from the support to grain i
    bool floor;
  };
  std::vector<Contact> contacts;
  Eigen::MatrixXd A;  // 2N x contacts: the unit normals
  Eigen::VectorXd b;  // 2N: the weights (0, m g)
  Eigen::VectorXd f, res;
  double floor_force = 0;
  // |(r_x, r_y)| of grain i
  double imbalance(std::size_t i) const {
    return std::hypot(res[static_cast<Eigen::Index>(2 * i)], res[static_cast<Eigen::Index>(2 * i + 1)]);
  }
};

ForceBalance solve_balance(const Snapshot& snap, const Scene& s, double gap) {
  ForceBalance fb;
  const std::size_t n = snap.r.size();
  const double tol = gap * (1.0 + 1e-9), half = 0.5 * s.width, g = 1.0;
  auto& cs = fb.contacts;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec2 p = snap.r[i];
    const double r = snap.radius[i];
    if (p.y - r <= tol) cs.push_back({i, n, 0.0, 1.0, true});
    if (p.x - r + half <= tol) cs.push_back({i, n, 1.0, 0.0, false});
    if (half - r - p.x <= tol) cs.push_back({i, n, -1.0, 0.0, false});
    if (s.height - r - p.y <= tol) cs.push_back({i, n, 0.0, -1.0, false});
    for (std::size_t j = i + 1; j < n; ++j) {
      const Vec2 d = snap.r[i] - snap.r[j];
      const double dist = std::sqrt(norm2(d));
      if (dist - (r + snap.radius[j]) <= tol) cs.push_back({i, j, d.x / dist, d.y / dist, false});
    }
  }
  Eigen::MatrixXd& A = fb.A;
  Eigen::VectorXd& b = fb.b;
  A = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(2 * n), static_cast<Eigen::Index>(cs.size()));
  b.resize(static_cast<Eigen::Index>(2 * n));
  for (std::size_t i = 0; i < n; ++i) {
    b[static_cast<Eigen::Index>(2 * i)] = 0.0;
    b[static_cast<Eigen::Index>(2 * i + 1)] = snap.mass[i] * g;
  }
  for (std::size_t k = 0; k < cs.size(); ++k) {
    const auto& c = cs[k];
    const auto col = static_cast<Eigen::Index>(k);
    A(static_cast<Eigen::Index>(2 * c.i), col) += c.nx;
    A(static_cast<Eigen::Index>(2 * c.i + 1), col) += c.ny;
    if (c.j < n) {  // the reaction on the other grain
      A(static_cast<Eigen::Index>(2 * c.j), col) -= c.nx;
      A(static_cast<Eigen::Index>(2 * c.j + 1), col) -= c.ny;
    }
  }
  fb.f = nnls(A, b);
  fb.res = A * fb.f - b;
  for (std::size_t k = 0; k < cs.size(); ++k) {
    if (cs[k].floor) fb.floor_force += fb.f[static_cast<Eigen::Index>(k)];
  }
  return fb;
}

TEST(RestForceBalance, SolverBalancesAKnownStaticStack) {
  // The control for the two tests below: three equal grains in a box two
  // diameters wide, two on the floor touching each other and the walls, one
  // on top of them: an exact frictionless equilibrium (each upper contact
  // carries m g / sqrt(3), each wall m g / (2 sqrt(3)), the floor m g 3/2
  // under each lower grain). The solver must find it to rounding.
  Scene s;
  s.domain = DomainKind::kBox;
  s.width = 4;
  s.height = 20;
  Snapshot snap;
  const double h = std::sqrt(3.0);
  snap.r = {{-1.0, 1.0}, {1.0, 1.0}, {0.0, 1.0 + h}};
  snap.v.assign(3, {0.0, 0.0});
  snap.radius.assign(3, 1.0);
  snap.mass.assign(3, 1.0);
  const ForceBalance fb = solve_balance(snap, s, 1e-9);
  ASSERT_EQ(fb.contacts.size(), 7u);  // two floor and two wall contacts, three grain pairs
  for (std::size_t i = 0; i < 3; ++i) EXPECT_LT(fb.imbalance(i), 1e-12) << "grain " << i;
  EXPECT_NEAR(fb.floor_force, 3.0, 1e-12);
  for (std::size_t k = 0; k < fb.contacts.size(); ++k) {
    const auto& c = fb.contacts[k];
    if (c.j == 2 || c.i == 2) {
      EXPECT_NEAR(fb.f[static_cast<Eigen::Index>(k)], 1.0 / h, 1e-12);
    }
  }
}

Scene resting_column() {
  return set_scene_keys(load_scene(kBox),
                        {"rest.enabled=true", "grains.count=60", "domain.width=16", "domain.height=60"});
}

TEST(Rest, RestingColumnCarriesItsWeightOnTheFloor) {
  // The floor's pressure sum f_floor / W from the force balance must equal
  // the weight N m g / W, and the two differ by at most the solve's vertical
  // residual sum |r_y| / W: that is the error it is compared within.
  const Scene s = resting_column();
  Engine e(s);
  ASSERT_EQ(run_to_rest(e, 20'000'000).reason, StopReason::kAtRest);
  const Snapshot snap = e.snapshot();
  const std::size_t n = snap.r.size();
  const ForceBalance fb = solve_balance(snap, s, s.rest_gap);
  double ry = 0, r1 = 0;
  for (std::size_t i = 0; i < n; ++i) ry += std::abs(fb.res[static_cast<Eigen::Index>(2 * i + 1)]);
  for (Eigen::Index k = 0; k < fb.res.size(); ++k) r1 += std::abs(fb.res[k]);
  const double weight = static_cast<double>(n) * s.mass;
  const double pressure = fb.floor_force / s.width, err = ry / s.width;
  std::printf(
      "resting column: %zu grains, %zu contacts, floor pressure %.6g (weight / W = %.6g), error %.3g; "
      "force imbalance sum |r| = %.3g (%.3g of the weight)\n",
      n, fb.contacts.size(), pressure, weight / s.width, err, r1, r1 / weight);
  EXPECT_NEAR(pressure, weight / s.width, err + 1e-12 * weight) << "floor force " << fb.floor_force << " of " << weight;
}

TEST(Rest, RestingColumnForceBalancePerGrain) {
  // The same network grain by grain. The sleep rule checks each grain against
  // its own supports (SupportCone: -g inside the cone of its contact normals)
  // and a cluster falling asleep together against each other, never the load
  // the resting grains then carry from above, so the frozen network is not an
  // exact frictionless equilibrium (docs/physics.md "Grains at rest"). Measured
  // on this pile (docs/extremes.md): the least imbalance any contact forces
  // f >= 0 can leave is 0.29 m g for the median grain, 0.89 m g at most, and
  // one grain of 60 balances to 1e-9 m g. Asserted: the solve is optimal (the
  // Karush-Kuhn-Tucker conditions of NNLS hold, so the imbalance is the
  // network's and not the solver's), and every grain's imbalance is below its
  // own weight m g: the network carries part of every grain (a grain at m g
  // would be held by nothing). An exact balance (imbalance ~1e-12 m g, the
  // rounding of the contact normals, as in the control above) is what the
  // model does not reach.
  const Scene s = resting_column();
  Engine e(s);
  ASSERT_EQ(run_to_rest(e, 20'000'000).reason, StopReason::kAtRest);
  const Snapshot snap = e.snapshot();
  const std::size_t n = snap.r.size();
  const ForceBalance fb = solve_balance(snap, s, s.rest_gap);
  // KKT: w = A^T (b - A f) <= 0 on every contact, = 0 where f > 0.
  const Eigen::VectorXd w = fb.A.transpose() * (fb.b - fb.A * fb.f);
  const double wtol = 1e-9 * fb.b.norm();
  for (Eigen::Index k = 0; k < w.size(); ++k) {
    EXPECT_LT(w[k], wtol) << "contact " << k << ": NNLS not optimal";
    if (fb.f[k] > 0) {
      EXPECT_LT(std::abs(w[k]), wtol) << "contact " << k << ": NNLS not optimal";
    }
  }
  std::vector<double> im(n);
  for (std::size_t i = 0; i < n; ++i) im[i] = fb.imbalance(i) / snap.mass[i];
  std::vector<double> sorted = im;
  std::sort(sorted.begin(), sorted.end());
  std::size_t exact = 0;
  double sum = 0;
  for (double x : im) {
    exact += x < 1e-9;
    sum += x;
  }
  std::printf("per-grain imbalance / (m g): median %.3g, 90%% %.3g, max %.3g, mean %.3g; %zu of %zu balanced to 1e-9\n",
              sorted[n / 2], sorted[(9 * n) / 10], sorted[n - 1], sum / static_cast<double>(n), exact, n);
  for (std::size_t i = 0; i < n; ++i) {
    EXPECT_LT(im[i], 1.0) << "grain " << i << " at " << snap.r[i].x << ", " << snap.r[i].y;
  }
}

// --- checkpoints, the default, the stall detector ------------------------------------

TEST(Rest, CheckpointWithRestingGrainsContinuesBitIdentically) {
  Scene s = set_scene_keys(load_scene(kBox), {"rest.enabled=true"});
  Engine a(s);
  RunLimits lim;
  lim.events = 1000;
  while (a.resting_grains() < 40 && a.time() < 100) a.run(lim);
  ASSERT_GE(a.resting_grains(), 40u);
  ASSERT_LT(a.resting_grains(), a.grains());
  const fs::path ck = temp_path("ck.h5");
  write_checkpoint(a, ck.string());
  Engine b = read_checkpoint(ck.string());
  EXPECT_EQ(b.resting_grains(), a.resting_grains());
  EXPECT_EQ(b.state_hash(), a.state_hash());
  const RunResult ra = run_to_rest(a, 20'000'000), rb = run_to_rest(b, 20'000'000);
  EXPECT_EQ(ra.reason, StopReason::kAtRest);
  EXPECT_EQ(rb.reason, ra.reason);
  EXPECT_EQ(rb.events, ra.events);
  EXPECT_EQ(b.state_hash(), a.state_hash());
  const Snapshot sa = a.snapshot(), sb = b.snapshot();
  EXPECT_EQ(std::memcmp(sa.r.data(), sb.r.data(), sa.r.size() * sizeof(Vec2)), 0);
  const Counters &ca = a.counters(), &cb = b.counters();
  EXPECT_EQ(ca.rest_sleeps, cb.rest_sleeps);
  EXPECT_EQ(ca.rest_wakes, cb.rest_wakes);
  EXPECT_EQ(ca.rest_bounces, cb.rest_bounces);
  EXPECT_EQ(ca.rest_kicks, cb.rest_kicks);
  EXPECT_EQ(ca.energy_removed_by_rest, cb.energy_removed_by_rest);
  EXPECT_EQ(ca.energy_added_by_rest, cb.energy_added_by_rest);
  EXPECT_EQ(ca.rest_load_impulse, cb.rest_load_impulse);
  fs::remove(ck);
}

TEST(Rest, OlderCheckpointsLoadWithEveryGrainAwake) {
  // A checkpoint of the format before resting grains existed (tests/data,
  // written by an earlier build) loads with every grain awake and runs.
  for (const char* name : {"legacy-cells-v2-0.h5", "legacy-cells-0.h5"}) {
    Engine old = read_checkpoint(std::string(GRANULAR_SOURCE_DIR) + "/tests/data/" + name);
    EXPECT_FALSE(old.scene().rest) << name;
    EXPECT_EQ(old.resting_grains(), 0u) << name;
    RunLimits lim;
    lim.events = 1000;
    EXPECT_EQ(old.run(lim).events, 1000u) << name;
  }
  // A state with rest on but without the rest datasets (as a reader that
  // drops them would see it): every grain awake, which the restore checks.
  Scene s = set_scene_keys(load_scene(kBox), {"rest.enabled=true"});
  Engine a(s);
  RunLimits lim;
  lim.events = 2000;
  while (a.resting_grains() == 0 && a.time() < 100) a.run(lim);
  EngineState st = a.capture_state();
  st.rest_since.clear();
  st.rest_counts.clear();
  st.rest_energy.clear();
  ASSERT_GT(a.resting_grains(), 0u);
  EXPECT_THROW(Engine::restore(s, st, "state"), std::runtime_error);  // resting grains without rest_since
}

TEST(Rest, OffChangesNothing) {
  // rest.enabled = false with every other rest key changed: the same bits as the default.
  const Scene s0 = load_scene(kBox);
  const Scene s1 = set_scene_keys(
      s0, {"rest.v_sleep=0.5", "rest.v_wake=2.0", "rest.gap=0.01", "rest.v_elastic=0.3", "rest.v_min=0.2"});
  Engine a(s0), b(s1);
  RunLimits lim;
  lim.events = 200000;
  a.run(lim);
  b.run(lim);
  EXPECT_EQ(a.state_hash(), b.state_hash());
  EXPECT_EQ(b.counters().rest_sleeps, 0u);
  EXPECT_EQ(b.resting_grains(), 0u);
}

TEST(Rest, StallDetectorDoesNotFireWithRestingGrains) {
  // A sensitive stall limit (a fall of the time per collision by half) stops
  // the settling box without resting grains; with them it rests instead.
  Scene s = load_scene(kBox);
  RunLimits lim;
  lim.events = 20'000'000;
  lim.stall_ratio = 0.5;
  {
    Engine e(s);
    const StopReason r = e.run(lim).reason;
    EXPECT_TRUE(r == StopReason::kStalled || r == StopReason::kCollapse) << stop_reason_name(r);
  }
  s = set_scene_keys(s, {"rest.enabled=true"});
  Engine e(s);
  lim.until_rest = true;
  EXPECT_EQ(e.run(lim).reason, StopReason::kAtRest);
}

// --- granular run --until-rest ---------------------------------------------------------

class RestCli : public test::CliTest {
 protected:
  RestCli() : CliTest("granular-rest-cli") {}
};

TEST_F(RestCli, UntilRestEndsAtRestWithExitZero) {
  const test::Result t =
      sh("'" + test::kTool + "' run '" + kBox +
         "' --scene-set rest.enabled=true --until-rest --events 2e7 --summary '" + path("s.json") + "'");
  ASSERT_EQ(t.rc, 0) << t.out << t.err;
  EXPECT_NE(t.out.find("stop reason:                at_rest"), std::string::npos) << t.out;
  EXPECT_NE(t.out.find("resting grains:             150 now"), std::string::npos) << t.out;
  EXPECT_NE(t.out.find("rest energy:"), std::string::npos) << t.out;
  const std::string j = test::slurp(path("s.json"));
  EXPECT_NE(j.find("\"stop_reason\": \"at_rest\""), std::string::npos) << j;
  EXPECT_NE(j.find("\"grains_resting\": 150"), std::string::npos) << j;
  EXPECT_NE(j.find("\"kinetic_energy\": 0.0"), std::string::npos) << j;
}

TEST_F(RestCli, UntilRestNeedsRestingGrains) {
  const test::Result t = sh("'" + test::kTool + "' run '" + kBox + "' --until-rest --events 1000");
  EXPECT_EQ(t.rc, 2);
  EXPECT_NE(t.err.find("--until-rest needs resting grains"), std::string::npos) << t.err;
}

}  // namespace
