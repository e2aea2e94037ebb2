// The collision rules, checked through the engine on every event record.
//
// Pair rule (paper Eq. 1; DESIGN.md), equal masses m = 1,
// q = (r2 - r1) / |r2 - r1|:
//   v1' = v1 + (1+mu)/2 ((v2-v1).q) q,   v2' = v2 - (1+mu)/2 ((v2-v1).q) q,
// so momentum is conserved, the normal relative velocity becomes -mu times
// its value, the tangential one is unchanged, and the energy lost is
// (1-mu^2)/4 ((v1-v2).q)^2. Walls: v' = (-v_n, mu_wall v_t) (side walls of the
// paper; every wall of a box); the chute ceiling is specular and elastic; the
// sieve reflects v_y -> -v_y. The TC model (Luding & McNamara, Granular Matter
// 1, 113 (1998)) makes a collision elastic when either grain collided less
// than tc ago.
//
// Tolerances are rounding bounds: one collision is a handful of floating-point
// operations on numbers of size |v|, so identities hold to a few ulps of |v|
// (1e-14 relative) or of |v|^2 (energies, 1e-13 relative); contact distances
// come from a root of a quadratic and are checked to 1e-10.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <ostream>
#include <vector>

#include "granular/granular.hpp"

namespace {

using namespace granular;

// Minimum-image separation (identity outside periodic domains).
Vec2 separation(Vec2 r1, Vec2 r2, const Scene& s) {
  Vec2 d = r2 - r1;
  if (s.domain == DomainKind::kPeriodic) {
    d.x -= s.width * std::round(d.x / s.width);
    d.y -= s.height * std::round(d.y / s.height);
  }
  return d;
}

// Checks every record it receives against the rules and keeps the worst
// deviation of each identity (asserted by the test afterwards, so a failure
// reports the size of the error instead of a million lines).
class RuleChecker : public Observer {
 public:
  std::uint32_t wants() const override { return kPairEvents | kWallEvents | kSieveEvents | kInjectionEvents; }

  void on_attach(const Scene& s, const Sample& st) override {
    scene = s;
    radius.assign(st.radius.begin(), st.radius.end());
    t_last.assign(radius.size(), -std::numeric_limits<double>::infinity());
  }

  void on_pair(const PairCollision& c) override {
    ++pairs;
    const double m = scene.mass;
    const double vscale = norm(c.v1_before) + norm(c.v2_before);
    const double escale = 0.5 * m * (norm2(c.v1_before) + norm2(c.v2_before));
    // Momentum.
    const Vec2 dp = (c.v1_after + c.v2_after) - (c.v1_before + c.v2_before);
    worst(momentum, norm(dp) / vscale);
    // Energy: the kinetic energy lost equals the record's energy_lost, which
    // equals (1 - mu^2)/4 m ((v1 - v2).q)^2 with the restitution used.
    const double vn = dot(c.v1_before - c.v2_before, c.q);
    const double mu = c.restitution;
    const double de = escale - 0.5 * m * (norm2(c.v1_after) + norm2(c.v2_after));
    worst(energy_balance, std::abs(de - c.energy_lost) / escale);
    worst(energy_formula, std::abs(c.energy_lost - 0.25 * (1 - mu * mu) * m * vn * vn) / escale);
    // Geometry: q is a unit vector along r2 - r1, at contact.
    const Vec2 d = separation(c.r1, c.r2, scene);
    worst(q_unit, std::abs(norm(c.q) - 1.0));
    worst(q_direction, norm(d * (1.0 / norm(d)) - c.q));
    worst(contact, std::abs(c.distance - (radius[c.i] + radius[c.j])));
    worst(distance_record, std::abs(norm(d) - c.distance));
    // Normal relative velocity reversed and scaled by mu, tangential kept;
    // the grains were approaching.
    const Vec2 t{-c.q.y, c.q.x};
    const double un_before = dot(c.v2_before - c.v1_before, c.q);
    const double un_after = dot(c.v2_after - c.v1_after, c.q);
    if (!(un_before < 0)) ++receding;
    worst(normal, std::abs(un_after + mu * un_before) / vscale);
    worst(tangential, std::abs(dot(c.v2_after - c.v1_after, t) - dot(c.v2_before - c.v1_before, t)) / vscale);
    // The rule itself.
    const double k = 0.5 * (1 + mu) * dot(c.v2_before - c.v1_before, c.q);
    worst(rule, (norm(c.v1_after - (c.v1_before + k * c.q)) + norm(c.v2_after - (c.v2_before - k * c.q))) / vscale);
    // Restitution used: the scene's mu, or 1 under the TC model when either
    // grain collided less than tc ago (pair collisions only).
    double expect_mu = scene.mu;
    if (scene.collapse_model == CollapseModel::kTC &&
        (c.time - t_last[c.i] < scene.tc || c.time - t_last[c.j] < scene.tc)) {
      expect_mu = 1.0;
      ++elastic;
    }
    if (c.restitution != expect_mu) ++wrong_restitution;
    t_last[c.i] = t_last[c.j] = c.time;
    records.push_back(c);
  }

  void on_wall(const WallCollision& w) override {
    ++walls;
    const double r = radius[w.id];
    const double half = 0.5 * scene.width;
    const bool elastic_ceiling = w.wall == Wall::kCeiling && scene.domain == DomainKind::kChute;
    const double ft = elastic_ceiling ? 1.0 : scene.mu_wall;
    if (w.restitution_t != ft) ++wall_rule_broken;
    switch (w.wall) {
      case Wall::kLeft:
      case Wall::kRight: {
        // v' = (-v_x, mu_wall v_y), moving into the wall before.
        const bool into = w.wall == Wall::kLeft ? w.v_before.x < 0 : w.v_before.x > 0;
        if (!into || w.v_after.x != -w.v_before.x || w.v_after.y != ft * w.v_before.y) ++wall_rule_broken;
        const double x_contact = w.wall == Wall::kLeft ? -half + r : half - r;
        worst(wall_contact, std::abs(w.r.x - x_contact));
        break;
      }
      case Wall::kFloor:
      case Wall::kCeiling: {
        const bool into = w.wall == Wall::kFloor ? w.v_before.y < 0 : w.v_before.y > 0;
        if (!into || w.v_after.y != -w.v_before.y || w.v_after.x != ft * w.v_before.x) ++wall_rule_broken;
        const double y_contact = w.wall == Wall::kFloor ? r : scene.height - r;
        worst(wall_contact, std::abs(w.r.y - y_contact));
        break;
      }
    }
  }

  void on_sieve(const SieveEvent& e) override {
    ++sieves;
    worst(sieve_contact, std::abs(e.r.y - radius[e.id]));
    if (!(e.v_before.y < 0)) ++sieve_rule_broken;
    if (e.outcome == SieveOutcome::kReflected) {
      ++reflected;
      if (e.v_after.x != e.v_before.x || e.v_after.y != -e.v_before.y) ++sieve_rule_broken;
    } else if (!(e.v_after == e.v_before)) {
      ++sieve_rule_broken;
    }
  }

  void on_injection(const Injection& e) override {
    radius[e.id] = e.radius;
    t_last[e.id] = -std::numeric_limits<double>::infinity();  // a new grain has no history
  }

  // Asserts every identity at the tolerances of the header comment.
  void expect_all_exact() const {
    std::printf(
        "%llu pairs, %llu walls, %llu sieve; worst: momentum %.1e, energy %.1e / %.1e, |q|-1 %.1e, "
        "q dir %.1e, contact %.1e, normal %.1e, tangential %.1e, rule %.1e, wall contact %.1e, sieve "
        "contact %.1e; %llu made elastic by TC\n",
        static_cast<unsigned long long>(pairs), static_cast<unsigned long long>(walls),
        static_cast<unsigned long long>(sieves), momentum, energy_balance, energy_formula, q_unit, q_direction, contact,
        normal, tangential, rule, wall_contact, sieve_contact, static_cast<unsigned long long>(elastic));
    EXPECT_LT(momentum, 1e-14);
    EXPECT_LT(energy_balance, 1e-13);
    EXPECT_LT(energy_formula, 1e-13);
    EXPECT_LT(q_unit, 1e-14);
    EXPECT_LT(q_direction, 1e-12);
    EXPECT_LT(contact, 1e-10);
    EXPECT_LT(distance_record, 1e-12);
    EXPECT_LT(normal, 1e-14);
    EXPECT_LT(tangential, 1e-14);
    EXPECT_LT(rule, 1e-14);
    EXPECT_EQ(receding, 0u);
    EXPECT_EQ(wrong_restitution, 0u);
    EXPECT_EQ(wall_rule_broken, 0u);
    EXPECT_LT(wall_contact, 1e-10);
    EXPECT_EQ(sieve_rule_broken, 0u);
    EXPECT_LT(sieve_contact, 1e-10);
  }

  Scene scene;
  std::vector<double> radius, t_last;
  std::vector<PairCollision> records;
  std::uint64_t pairs = 0, walls = 0, sieves = 0, reflected = 0, elastic = 0;
  std::uint64_t receding = 0, wrong_restitution = 0, wall_rule_broken = 0, sieve_rule_broken = 0;
  double momentum = 0, energy_balance = 0, energy_formula = 0, q_unit = 0, q_direction = 0, contact = 0,
         distance_record = 0, normal = 0, tangential = 0, rule = 0, wall_contact = 0, sieve_contact = 0;

 private:
  static void worst(double& w, double x) { w = std::max(w, x); }
};

// A scene without gravity in a box or periodic domain, for hand-placed grains.
Scene flat_scene(DomainKind kind, double width, double height, int grains, double mu) {
  Scene s;
  s.domain = kind;
  s.sieve = false;
  s.gravity = {0.0, 0.0};
  s.width = width;
  s.height = height;
  s.grains = grains;
  s.eps_d = 0.0;
  s.mu = mu;
  s.mu_wall = mu;
  s.collapse_model = CollapseModel::kNone;
  return s;
}

// ---------------------------------------------------------------------------
// Hand-computed collisions.

TEST(PairRule, HeadOn) {
  // Two unit disks 4 apart closing at speed 2: contact at t = 1 exactly,
  // v1' = (1 - (1 + mu), 0) = (-0.9, 0), v2' = (0.9, 0), lost (1-mu^2)/4 * 4.
  const Scene s = flat_scene(DomainKind::kPeriodic, 20, 20, 2, 0.9);
  Engine e(s, {{{-2, 10}, {1, 0}, 2.0}, {{2, 10}, {-1, 0}, 2.0}});
  RuleChecker rc;
  e.attach(&rc);
  const Vec2 p0 = e.momentum();
  ASSERT_EQ(e.run({.collisions = 1}).reason, StopReason::kCollisions);
  ASSERT_EQ(rc.records.size(), 1u);
  const PairCollision& c = rc.records[0];
  EXPECT_NEAR(c.time, 1.0, 1e-15);
  EXPECT_NEAR(c.distance, 2.0, 1e-15);
  EXPECT_EQ(c.restitution, 0.9);
  EXPECT_NEAR(c.energy_lost, 0.19, 1e-15);
  const Vec2 va = c.i == 0 ? c.v1_after : c.v2_after, vb = c.i == 0 ? c.v2_after : c.v1_after;
  EXPECT_NEAR(va.x, -0.9, 1e-15);
  EXPECT_NEAR(vb.x, 0.9, 1e-15);
  EXPECT_EQ(va.y, 0.0);
  EXPECT_EQ(vb.y, 0.0);
  EXPECT_EQ(e.momentum(), p0);
  EXPECT_NEAR(e.counters().energy_dissipated, 0.19, 1e-15);
  rc.expect_all_exact();
}

TEST(PairRule, ObliqueContactTimeAndNormal) {
  // Grain 1 moving (-1, 0) at height offset 1 towards grain 0 at rest: contact
  // when the centres are (sqrt 3, 1) apart, at t = 5 - sqrt 3, with
  // q = (sqrt 3 / 2, 1 / 2) from grain 0 to grain 1.
  const double mu = 0.7;
  const Scene s = flat_scene(DomainKind::kBox, 30, 30, 2, mu);
  Engine e(s, {{{0, 10}, {0, 0}, 2.0}, {{5, 11}, {-1, 0}, 2.0}});
  RuleChecker rc;
  e.attach(&rc);
  ASSERT_EQ(e.run({.collisions = 1}).reason, StopReason::kCollisions);
  ASSERT_EQ(rc.records.size(), 1u);
  PairCollision c = rc.records[0];
  if (c.i == 1) {  // orient the record from grain 0 to grain 1
    std::swap(c.r1, c.r2);
    std::swap(c.v1_before, c.v2_before);
    std::swap(c.v1_after, c.v2_after);
    c.q = -c.q;
  }
  const double s3 = std::sqrt(3.0);
  EXPECT_NEAR(c.time, 5.0 - s3, 1e-14);
  EXPECT_NEAR(c.r1.x, 0.0, 1e-14);
  EXPECT_NEAR(c.r1.y, 10.0, 1e-14);
  EXPECT_NEAR(c.r2.x, s3, 1e-14);
  EXPECT_NEAR(c.r2.y, 11.0, 1e-14);
  EXPECT_NEAR(c.q.x, s3 / 2, 1e-15);
  EXPECT_NEAR(c.q.y, 0.5, 1e-15);
  // (v2 - v1).q = -sqrt(3)/2; v1' = (1 + mu)/2 (-sqrt(3)/2) q, v2' = v2 - the same.
  const double k = 0.5 * (1 + mu) * (-s3 / 2);
  EXPECT_NEAR(c.v1_after.x, k * s3 / 2, 1e-15);
  EXPECT_NEAR(c.v1_after.y, k * 0.5, 1e-15);
  EXPECT_NEAR(c.v2_after.x, -1 - k * s3 / 2, 1e-15);
  EXPECT_NEAR(c.v2_after.y, -k * 0.5, 1e-15);
  EXPECT_NEAR(c.energy_lost, 0.25 * (1 - mu * mu) * 0.75, 1e-15);
  rc.expect_all_exact();
}

TEST(PairRule, AcrossThePeriodicBoundary) {
  // Grains at x = -9 and x = 8 in a box of width 20 are 3 apart through the
  // boundary; moving apart in the box frame they meet across it at t = 0.5.
  const Scene s = flat_scene(DomainKind::kPeriodic, 20, 20, 2, 0.9);
  Engine e(s, {{{-9, 10}, {-1, 0}, 2.0}, {{8, 10}, {1, 0}, 2.0}});
  RuleChecker rc;
  e.attach(&rc);
  ASSERT_EQ(e.run({.collisions = 1}).reason, StopReason::kCollisions);
  ASSERT_EQ(rc.records.size(), 1u);
  const PairCollision& c = rc.records[0];
  EXPECT_NEAR(c.time, 0.5, 1e-14);
  EXPECT_NEAR(c.distance, 2.0, 1e-14);
  // q points from i to j through the boundary (minimum image), not across the box.
  const Vec2 expect_q = c.i == 0 ? Vec2{-1, 0} : Vec2{1, 0};
  EXPECT_NEAR(c.q.x, expect_q.x, 1e-15);
  EXPECT_NEAR(c.q.y, expect_q.y, 1e-15);
  const Snapshot st = e.snapshot();
  EXPECT_NEAR(st.v[0].x, 0.9, 1e-15);
  EXPECT_NEAR(st.v[1].x, -0.9, 1e-15);
  rc.expect_all_exact();
}

TEST(WallRule, SideWallOfABox) {
  // v = (-2, 1) from x = 0: meets the left wall (contact at x = -W/2 + r = -9)
  // at t = 4.5, then v' = (2, mu_wall * 1).
  Scene s = flat_scene(DomainKind::kBox, 20, 40, 1, 0.9);
  s.mu_wall = 0.6;
  Engine e(s, {{{0, 10}, {-2, 1}, 2.0}});
  struct Walls : Observer {
    std::uint32_t wants() const override { return kWallEvents; }
    void on_wall(const WallCollision& w) override { seen.push_back(w); }
    std::vector<WallCollision> seen;
  } obs;
  e.attach(&obs);
  e.run({.events = 1000});
  ASSERT_FALSE(obs.seen.empty());
  const WallCollision& w = obs.seen[0];
  EXPECT_EQ(w.wall, Wall::kLeft);
  EXPECT_NEAR(w.time, 4.5, 1e-13);
  EXPECT_NEAR(w.r.x, -9.0, 1e-13);
  EXPECT_NEAR(w.r.y, 14.5, 1e-13);
  EXPECT_EQ(w.v_after.x, 2.0);
  EXPECT_EQ(w.v_after.y, 0.6);
  EXPECT_EQ(w.restitution_t, 0.6);
}

TEST(WallRule, ChuteCeilingIsElasticAndSieveReflects) {
  // Chute without injection (p = 1: the sieve always reflects). A grain thrown
  // up from y = 10 with v_y = 10 under g = -1 meets the ceiling (y = H - r = 19)
  // at t = 10 - sqrt(82): specular and elastic. It then falls onto the sieve
  // (y = r = 1) and is reflected v_y -> -v_y exactly.
  Scene s;
  s.domain = DomainKind::kChute;
  s.width = 20;
  s.height = 20;
  s.grains = 1;
  s.eps_d = 0.0;
  s.mu = 0.9;
  s.mu_wall = 0.5;
  s.p = 1.0;
  Engine e(s, {{{0, 10}, {0.5, 10}, 2.0}});
  RuleChecker rc;
  e.attach(&rc);
  struct Log : Observer {
    std::uint32_t wants() const override { return kWallEvents | kSieveEvents; }
    void on_wall(const WallCollision& w) override { walls.push_back(w); }
    void on_sieve(const SieveEvent& v) override { sieves.push_back(v); }
    std::vector<WallCollision> walls;
    std::vector<SieveEvent> sieves;
  } log;
  e.attach(&log);
  e.run({.duration = 30.0});
  ASSERT_FALSE(log.walls.empty());
  ASSERT_FALSE(log.sieves.empty());
  const WallCollision& w = log.walls[0];
  EXPECT_EQ(w.wall, Wall::kCeiling);
  const double tc = 10.0 - std::sqrt(82.0);
  EXPECT_NEAR(w.time, tc, 1e-13);
  EXPECT_NEAR(w.r.y, 19.0, 1e-12);
  EXPECT_NEAR(w.v_before.y, 10.0 - tc, 1e-12);
  EXPECT_EQ(w.v_after.x, w.v_before.x);
  EXPECT_EQ(w.v_after.y, -w.v_before.y);
  EXPECT_EQ(w.restitution_t, 1.0);
  const SieveEvent& v = log.sieves[0];
  EXPECT_EQ(v.outcome, SieveOutcome::kReflected);
  EXPECT_NEAR(v.r.y, 1.0, 1e-12);
  EXPECT_EQ(v.v_after.y, -v.v_before.y);
  EXPECT_EQ(v.v_after.x, v.v_before.x);
  // Energy is conserved by both (the ceiling is elastic, the sieve specular):
  // free fall from the ceiling, E = v^2 / 2 + (-g) y is the same at both contacts.
  EXPECT_NEAR(0.5 * norm2(v.v_before) + v.r.y, 0.5 * norm2(w.v_before) + w.r.y, 1e-11);
  EXPECT_EQ(rc.sieve_rule_broken, 0u);
  EXPECT_EQ(rc.wall_rule_broken, 0u);
}

// The TC model: three grains in a row. A (moving +x at speed 1) hits B (at
// rest) at t = 1 with mu = 0.5: A keeps 0.25, B leaves at 0.75 and reaches C
// after `gap`; B then stops (an elastic head-on swap) and A catches it.
struct TcCase {
  CollapseModel model;
  double gap;                       // [time] from the first to the second collision
  std::vector<double> restitution;  // expected for the first three collisions
};
void PrintTo(const TcCase& c, std::ostream* os) {
  *os << (c.model == CollapseModel::kTC ? "tc model" : "no model") << ", second collision " << c.gap << " later";
}

class TcModel : public ::testing::TestWithParam<TcCase> {};

TEST_P(TcModel, RestitutionOfQuickRecollisions) {
  const TcCase& tc = GetParam();
  Scene s = flat_scene(DomainKind::kBox, 60, 20, 3, 0.5);
  s.collapse_model = tc.model;
  s.tc = 1e-4;
  // C sits where B (speed 0.75 after the first collision) touches it `gap` later.
  const double xc = 2.0 + 0.75 * tc.gap;
  Engine e(s, {{{-3, 10}, {1, 0}, 2.0}, {{0, 10}, {0, 0}, 2.0}, {{xc, 10}, {0, 0}, 2.0}});
  RuleChecker rc;
  e.attach(&rc);
  ASSERT_EQ(e.run({.collisions = 3}).reason, StopReason::kCollisions);
  ASSERT_EQ(rc.records.size(), 3u);
  EXPECT_NEAR(rc.records[0].time, 1.0, 1e-14);
  EXPECT_NEAR(rc.records[1].time, 1.0 + tc.gap, 1e-12);
  std::uint64_t elastic = 0;
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(rc.records[k].restitution, tc.restitution[k]) << "collision " << k;
    if (rc.records[k].restitution != s.mu) ++elastic;
  }
  EXPECT_EQ(e.counters().elastic_by_model, elastic);
  rc.expect_all_exact();
}

// gap 2e-5: collision 2 (B-C) comes 2e-5 after B's first, collision 3 (A
// catches the stopped B at t = 1 + 6e-5) 4e-5 after B's second: both < tc,
// both elastic. gap 2e-4 > tc: the second collision uses mu. Without the
// model every collision uses mu.
INSTANTIATE_TEST_SUITE_P(LudingMcNamara, TcModel,
                         ::testing::Values(TcCase{CollapseModel::kTC, 2e-5, {0.5, 1.0, 1.0}},
                                           TcCase{CollapseModel::kTC, 2e-4, {0.5, 0.5, 0.5}},
                                           TcCase{CollapseModel::kNone, 2e-5, {0.5, 0.5, 0.5}}),
                         [](const auto& info) {
                           return std::string(info.index == 0   ? "TcWithinTc"
                                              : info.index == 1 ? "TcAfterTc"
                                                                : "NoModel");
                         });

// The accounting of the same three collisions (gap 2e-5, tc model), by hand:
// collision 1 (A at 1 on B at rest) uses mu = 0.5 and loses
// (1 - 0.25)/4 * 1^2 = 0.1875; collision 2 (B at 0.75 on C, elastic) would
// have lost 0.1875 * 0.75^2 = 0.10546875; collision 3 (A at 0.25 on the
// stopped B, elastic) 0.1875 * 0.25^2 = 0.01171875.
TEST(TcModelAccounting, CountsAndEnergyKeptByHand) {
  Scene s = flat_scene(DomainKind::kBox, 60, 20, 3, 0.5);
  s.collapse_model = CollapseModel::kTC;
  s.tc = 1e-4;
  s.source = "three.toml";
  const double gap = 2e-5;
  Engine e(s, {{{-3, 10}, {1, 0}, 2.0}, {{0, 10}, {0, 0}, 2.0}, {{2.0 + 0.75 * gap, 10}, {0, 0}, 2.0}});
  const Counters before = e.counters();
  ASSERT_EQ(e.run({.collisions = 3}).reason, StopReason::kCollisions);
  const Counters& after = e.counters();
  EXPECT_EQ(after.elastic_by_model, 2u);
  EXPECT_NEAR(after.energy_kept_by_model, 0.10546875 + 0.01171875, 1e-15);
  EXPECT_NEAR(after.energy_dissipated, 0.1875, 1e-15);
  const GuardStats g = guard_stats(s, before, after);
  EXPECT_EQ(g.collisions, 3u);
  EXPECT_EQ(g.elastic_by_model, 2u);
  EXPECT_DOUBLE_EQ(g.elastic_fraction, 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(g.effective_mu, (0.5 + 1.0 + 1.0) / 3.0);  // the mean of the restitutions applied
  EXPECT_NEAR(g.energy_kept_fraction, 0.1171875 / (0.1875 + 0.1171875), 1e-15);
  // The warning names the file, the key and its value, only above the threshold.
  const std::string w = guard_warning(s, g, 0.05);
  EXPECT_NE(w.find("three.toml"), std::string::npos) << w;
  EXPECT_NE(w.find("collisions.tc = 0.0001"), std::string::npos) << w;
  EXPECT_NE(w.find("66.67%"), std::string::npos) << w;
  EXPECT_EQ(guard_warning(s, g, 0.7), "");
  s.collapse_model = CollapseModel::kNone;  // no model, no advice (nothing was changed by one)
  EXPECT_EQ(guard_warning(s, g, 0.0), "");
}

// ---------------------------------------------------------------------------
// Every event of real runs.

TEST(RulesInRuns, PeriodicPolydisperseInelasticGas) {
  // 400 polydisperse grains (eps_d = 0.1: 1.7 <= d <= 2.3), mu = 0.95, a
  // periodic box at packing ~0.35; 100 collisions per grain.
  Scene s;
  s.domain = DomainKind::kPeriodic;
  s.sieve = false;
  s.gravity = {0.0, 0.0};
  s.grains = 400;
  s.eps_d = 0.1;
  s.mu = 0.95;
  s.mu_wall = 0.95;
  s.collapse_model = CollapseModel::kNone;
  const double a = 1.2 * s.d_max();
  s.width = 20 * a;
  s.height = 20 * a * std::sqrt(3.0) / 2;
  s.init = InitKind::kLattice;
  s.init_spacing = 1.2 * (1 - 1e-9);
  s.seed = 7;
  Engine e(s);
  RuleChecker rc;
  e.attach(&rc);
  const double ke0 = e.kinetic_energy();
  const Vec2 p0 = e.momentum();
  ASSERT_EQ(e.run({.collisions = 20'000}).reason, StopReason::kCollisions);
  EXPECT_EQ(rc.pairs, 20'000u);
  rc.expect_all_exact();
  // Totals: momentum stays at its initial value (zero) to rounding; the
  // energy lost is the sum of the records' losses.
  EXPECT_LT(norm(e.momentum() - p0), 1e-12 * std::sqrt(2 * ke0 * 400));
  double lost = 0;
  for (const auto& c : rc.records) lost += c.energy_lost;
  EXPECT_NEAR(e.counters().energy_dissipated, lost, 1e-12 * ke0);
  EXPECT_NEAR(ke0 - e.kinetic_energy(), lost, 1e-10 * ke0);
}

TEST(RulesInRuns, BoxUnderGravityWithTcModel) {
  // 150 grains settling in a closed 30 x 60 box under gravity (the shipped
  // example scene), with walls using mu_wall = 0.7 and the TC model.
  Scene s = load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/box-inelastic.toml");
  s.mu_wall = 0.7;
  s.collapse_model = CollapseModel::kTC;
  Engine e(s);
  RuleChecker rc;
  e.attach(&rc);
  // Mechanical energy E = sum (v^2 / 2 - g . r) (m = 1) falls by exactly what
  // the pair and wall rules dissipate.
  auto energy = [&] {
    const Snapshot st = e.snapshot();
    double sum = 0;
    for (std::size_t i = 0; i < st.r.size(); ++i) sum += 0.5 * norm2(st.v[i]) - dot(s.gravity, st.r[i]);
    return sum;
  };
  const double e0 = energy();
  EXPECT_NE(e.run({.events = 300'000}).reason, StopReason::kCollapse);
  EXPECT_GT(rc.pairs, 10'000u);
  EXPECT_GT(rc.walls, 1'000u);
  rc.expect_all_exact();
  EXPECT_GT(e.counters().energy_dissipated, 0.0);
  EXPECT_NEAR(e0 - energy(), e.counters().energy_dissipated, 1e-10 * e0);
}

TEST(RulesInRuns, SmallChuteWithSieveAndInjection) {
  // A narrow chute (W = 20, 60 grains) draining through the sieve (p = 0.5)
  // and refilled from the band y in [80, 100 - r].
  Scene s;
  s.domain = DomainKind::kChute;
  s.width = 20;
  s.height = 100;
  s.grains = 60;
  s.mu = 0.9;
  s.mu_wall = 0.9;
  s.collapse_model = CollapseModel::kTC;
  s.p = 0.5;
  s.inject_height = 80;
  s.seed = 3;
  Engine e(s);
  RuleChecker rc;
  e.attach(&rc);
  e.run({.events = 300'000});
  EXPECT_GT(rc.pairs, 10'000u);
  EXPECT_GT(rc.walls, 1'000u);
  EXPECT_GT(rc.sieves, 500u);
  EXPECT_GT(rc.reflected, 0u);
  EXPECT_LT(rc.reflected, rc.sieves);
  rc.expect_all_exact();
}

}  // namespace
