// Engine behaviour at the edges: observers see only what they asked for,
// sampling never perturbs a trajectory, ids survive the spatial re-sorting,
// bad explicit states are refused, and states the dynamics cannot continue
// stop with a report instead of hanging.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "granular/granular.hpp"

namespace {

using namespace granular;

Scene periodic_gas(int n, double eta, std::uint64_t seed = 7) {
  Scene s;
  s.domain = DomainKind::kPeriodic;
  s.sieve = false;
  s.gravity = {0, 0};
  s.mu = 1.0;
  s.eps_d = 0.0;
  s.grains = n;
  const double area = n * M_PI / eta;
  s.width = std::sqrt(area);
  s.height = area / s.width;
  s.init = InitKind::kRandom;
  s.seed = seed;
  return s;
}

struct Counting : Observer {
  std::uint32_t mask;
  explicit Counting(std::uint32_t m) : mask(m) {}
  long pair = 0, wall = 0, sieve = 0, inj = 0, samples = 0;
  std::vector<double> sample_times;
  std::uint32_t wants() const override { return mask; }
  void on_pair(const PairCollision&) override { ++pair; }
  void on_wall(const WallCollision&) override { ++wall; }
  void on_sieve(const SieveEvent&) override { ++sieve; }
  void on_injection(const Injection&) override { ++inj; }
  void on_sample(const Sample& s) override {
    ++samples;
    sample_times.push_back(s.time);
  }
};

TEST(EngineEdge, ObserversGetOnlyWhatTheyWant) {
  Scene s;  // the default chute
  s.collapse_model = CollapseModel::kTC;
  Engine e(s);
  Counting pairs(kPairEvents), walls(kWallEvents | kSieveEvents), none(kNone);
  e.attach(&pairs);
  e.attach(&walls);
  e.attach(&none);
  const auto c0 = e.counters();
  e.run({.collisions = 200000});
  const auto& c = e.counters();
  EXPECT_EQ(pairs.pair, static_cast<long>(c.collisions - c0.collisions));
  EXPECT_EQ(pairs.wall + pairs.sieve + pairs.inj, 0);
  EXPECT_EQ(walls.pair, 0);
  EXPECT_EQ(walls.wall, static_cast<long>(c.wall_collisions - c0.wall_collisions));
  EXPECT_EQ(walls.sieve,
            static_cast<long>(c.sieve_reflections + c.sieve_escapes - c0.sieve_reflections - c0.sieve_escapes));
  EXPECT_GT(walls.sieve, 0);
  EXPECT_EQ(none.pair + none.wall + none.sieve + none.inj + none.samples, 0);
}

TEST(EngineEdge, SamplesComeOnScheduleAndDoNotPerturbTheTrajectory) {
  const Scene s = periodic_gas(400, 0.4);
  Engine a(s), b(s);
  Counting samples(kSampleEvents);
  b.attach(&samples);
  b.set_sample_interval(0.05);
  a.run({.collisions = 100000});
  b.run({.collisions = 100000});
  EXPECT_EQ(a.state_hash(), b.state_hash());  // sampling never touches the state
  ASSERT_GT(samples.samples, 10);
  for (std::size_t k = 0; k < samples.sample_times.size(); ++k) {
    EXPECT_NEAR(samples.sample_times[k], 0.05 * static_cast<double>(k + 1), 1e-12);
  }
}

TEST(EngineEdge, RunForADurationStopsExactlyThere) {
  Engine e(periodic_gas(200, 0.3));
  const auto r = e.run({.duration = 1.25});
  EXPECT_EQ(r.reason, StopReason::kTime);
  EXPECT_DOUBLE_EQ(e.time(), 1.25);
}

TEST(EngineEdge, IdsSurviveSpatialResorting) {
  // sync_every = 500 re-sorts the storage often; a huge value never does.
  // Over a short stretch (a few collisions per grain) both runs must agree
  // grain by grain to rounding, which they cannot if ids were scrambled.
  Scene s = periodic_gas(500, 0.4);
  Scene t = s;
  s.sync_every = 500;
  t.sync_every = 1000000000;
  Engine a(s), b(t);
  a.run({.collisions = 1500});
  b.run({.collisions = 1500});
  ASSERT_GT(a.counters().syncs, 2u);
  EXPECT_EQ(b.counters().syncs, 0u);
  const Snapshot sa = a.snapshot(), sb = b.snapshot();
  ASSERT_EQ(sa.r.size(), sb.r.size());
  double worst = 0;
  for (std::size_t i = 0; i < sa.r.size(); ++i) {
    worst = std::max(worst, norm(sa.r[i] - sb.r[i]));
    EXPECT_EQ(sa.radius[i], sb.radius[i]);
  }
  EXPECT_LT(worst, 1e-6);
}

TEST(EngineEdge, OverlappingExplicitStateIsRefused) {
  Scene s = periodic_gas(2, 0.1);
  std::vector<GrainState> grains = {{{0.0, 5.0}, {}, 2.0}, {{1.5, 5.0}, {}, 2.0}};
  try {
    Engine e(s, grains);
    FAIL() << "overlap accepted";
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("overlap"), std::string::npos) << e.what();
  }
}

TEST(EngineEdge, GrainRestingOnTheFloorStopsWithAReport) {
  // Monodisperse grains at rest exactly on the floor of a box (the lattice
  // keeps a gap, so the state is given explicitly): zero normal speed with
  // gravity into the floor; the run must stop, not loop.
  Scene s;
  s.domain = DomainKind::kBox;
  s.sieve = false;
  s.eps_d = 0.0;
  s.width = 20;
  s.height = 20;
  s.init_temperature = 0.0;
  std::vector<GrainState> grains;
  for (int k = 0; k < 6; ++k) grains.push_back({{-7.5 + 3.0 * k, 1.0}, {0.0, 0.0}, 2.0});
  s.grains = static_cast<int>(grains.size());
  Engine e(s, grains);
  const auto r = e.run({.events = 1000000});
  EXPECT_EQ(r.reason, StopReason::kCollapse);
  EXPECT_NE(r.message.find("rests on a floor"), std::string::npos) << r.message;
  EXPECT_LT(r.events, 10u);
}

}  // namespace
