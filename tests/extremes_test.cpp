// The engine at the edges of the scene space (docs/extremes.md): runs that
// cannot get anywhere stop with a reason instead of hanging or stalling
// silently; injection waits when the band is full; the lattice never starts
// grains in contact; the energy sums and the TC model keep their precision.
// Every run here is bounded by an event or time limit.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "granular/checkpoint.hpp"
#include "granular/granular.hpp"

namespace {

using namespace granular;
namespace fs = std::filesystem;

const std::string kChute = std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/chute-w50-mu0.9-p0.5.toml";

fs::path temp_path(const std::string& name) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return fs::temp_directory_path() /
         ("granular-extremes-" + std::to_string(getpid()) + "-" + info->name() + "-" + name);
}

// Smallest centre distance / (r_i + r_j) over all pairs of grains inside the
// domain (waiting grains, held below the floor, excluded); O(N^2), small N.
double min_contact_ratio(const Snapshot& s) {
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < s.r.size(); ++i) {
    if (s.r[i].y < 0) continue;
    for (std::size_t j = i + 1; j < s.r.size(); ++j) {
      if (s.r[j].y < 0) continue;
      const double d = std::sqrt(norm2(s.r[j] - s.r[i]));
      best = std::min(best, d / (s.radius[i] + s.radius[j]));
    }
  }
  return best;
}

// Counts injections and sums the pair losses in extended precision.
struct Tally : Observer {
  std::uint64_t injections = 0;
  long double pair_loss = 0;
  long double wall_loss = 0;
  std::uint32_t wants() const override { return kInjectionEvents | kPairEvents | kWallEvents; }
  void on_injection(const Injection&) override { ++injections; }
  void on_pair(const PairCollision& c) override { pair_loss += c.energy_lost; }
  void on_wall(const WallCollision& w) override {
    const long double b2 =
        static_cast<long double>(w.v_before.x) * w.v_before.x + static_cast<long double>(w.v_before.y) * w.v_before.y;
    const long double a2 =
        static_cast<long double>(w.v_after.x) * w.v_after.x + static_cast<long double>(w.v_after.y) * w.v_after.y;
    wall_loss += 0.5L * (b2 - a2);  // unit mass
  }
};

// A closed-floor chute: a pile on a sieve that reflects every grain (p = 1).
// Smaller piles (40 or 100 grains at W = 10 or 20) end in a detected collapse
// within 1e6 collisions instead; this one stalls after about 3e7 (~20 s).
Scene closed_pile(int grains, CollapseModel model) {
  Scene s;
  s.domain = DomainKind::kChute;
  s.width = 20;
  s.height = 100;
  s.inject_height = 90;
  s.grains = grains;
  s.p = 1.0;
  s.collapse_model = model;
  s.seed = 5;
  return s;
}

// --- no silent stall ------------------------------------------------------------

TEST(Stall, ClosedFloorPileWithoutModelStopsAsStalled) {
  // Without a collapse model an inelastic pile on a closed floor makes ever
  // more collisions per unit time; the detector must stop it (before the
  // event bound) with the grains named.
  Scene s = closed_pile(400, CollapseModel::kNone);
  Engine e(s);
  const RunResult r = e.run({.events = 100'000'000});
  std::printf("closed pile, no model: reason %s after %llu events, %llu collisions, t = %g\n%s\n",
              stop_reason_name(r.reason), static_cast<unsigned long long>(r.events),
              static_cast<unsigned long long>(r.collisions), r.time, r.message.c_str());
  ASSERT_EQ(r.reason, StopReason::kStalled) << r.message;
  ASSERT_FALSE(r.collapse_grains.empty());
  for (std::uint32_t id : r.collapse_grains) EXPECT_LT(id, e.grains());
  EXPECT_NE(r.message.find("stalled at t = "), std::string::npos);
  EXPECT_NE(r.message.find(std::to_string(r.collapse_grains[0]) + " ("), std::string::npos) << r.message;
  EXPECT_GT(r.collapse_rate, 0.0);
  EXPECT_GT(min_contact_ratio(e.snapshot()), 1.0 - 1e-10);
}

TEST(Stall, ClosedFloorPileBouncingOnTheFloorStopsAsStalled) {
  // The same pile with the impulse along d (impulse_rule = 1, set through
  // EngineState): its trajectory differs, and a grain ends bouncing on the
  // elastic floor at ever shorter intervals under inelastic neighbours, with
  // few pair collisions (this trajectory ran 1e8 events with 8e5 pair
  // collisions unreported while the detector counted pair collisions only).
  // Counting every velocity change, the detector stops it and names grains.
  const Scene s = closed_pile(400, CollapseModel::kNone);
  EngineState st = Engine(s).capture_state();
  st.impulse_rule = 1;
  Engine e = Engine::restore(s, st, "closed pile along d");
  const RunResult r = e.run({.events = 100'000'000});
  const Counters& k = e.counters();
  std::printf(
      "closed pile along d: reason %s after %llu events, %llu collisions, %llu wall and %llu floor hits, "
      "t = %g\n%s\n",
      stop_reason_name(r.reason), static_cast<unsigned long long>(r.events),
      static_cast<unsigned long long>(r.collisions), static_cast<unsigned long long>(k.wall_collisions),
      static_cast<unsigned long long>(k.sieve_reflections), r.time, r.message.c_str());
  ASSERT_EQ(r.reason, StopReason::kStalled) << r.message;
  ASSERT_FALSE(r.collapse_grains.empty());
  for (std::uint32_t id : r.collapse_grains) EXPECT_LT(id, e.grains());
  EXPECT_NE(r.message.find(std::to_string(r.collapse_grains[0]) + " ("), std::string::npos) << r.message;
  EXPECT_NE(r.message.find("velocity changes"), std::string::npos) << r.message;
  EXPECT_GT(min_contact_ratio(e.snapshot()), 1.0 - 1e-10);
}

TEST(Stall, WindowIsSavedAndOlderStatesWithoutItContinue) {
  // The window's start in velocity changes travels with the state; a state
  // without it (written before it existed) restores, counting from stall_c0,
  // and continues the same trajectory bit for bit.
  const Scene s = closed_pile(400, CollapseModel::kNone);
  Engine a(s);
  ASSERT_EQ(a.run({.events = 3 * kCheckEvery + 17}).reason, StopReason::kEvents);
  EngineState st = a.capture_state();
  ASSERT_NE(st.stall_v0, EngineState::kStallV0Absent);
  EXPECT_GE(st.stall_v0, st.stall_c0);
  Engine b = Engine::restore(s, st, "with stall_v0");
  EXPECT_EQ(b.capture_state().stall_v0, st.stall_v0);
  EngineState old = st;
  old.stall_v0 = EngineState::kStallV0Absent;
  Engine c = Engine::restore(s, old, "without stall_v0");
  const Counters& k = a.counters();
  EXPECT_EQ(c.capture_state().stall_v0, st.stall_c0 + k.wall_collisions + k.sieve_reflections);
  for (Engine* x : {&a, &b, &c}) x->run({.events = 200'000});
  EXPECT_EQ(b.state_hash(), a.state_hash());
  EXPECT_EQ(c.state_hash(), a.state_hash());
  old.stall_v0 = a.counters().events * 4;  // more than every velocity change: refused
  EXPECT_THROW(Engine::restore(s, old, "edited.h5"), std::exception);
}

TEST(Stall, DetectionOffRunsToTheLimit) {
  Scene s = closed_pile(400, CollapseModel::kNone);
  Engine e(s);
  const RunResult r = e.run({.events = 3'000'000, .stall_ratio = 0.0});
  EXPECT_TRUE(r.reason == StopReason::kEvents || r.reason == StopReason::kCollapse) << r.message;
}

TEST(Stall, FlowingChuteDoesNotStall) {
  // The shipped chute from its lattice start through the transient (the time
  // per collision changes most there).
  Engine e(load_scene(kChute));
  const RunResult r = e.run({.collisions = 3'000'000});
  EXPECT_EQ(r.reason, StopReason::kCollisions) << r.message;
}

// --- limits -----------------------------------------------------------------------

TEST(Limits, OneGrainCannotReachACollisionCount) {
  Scene s;
  s.domain = DomainKind::kPeriodic;
  s.gravity = {0, 0};
  s.width = s.height = 20;
  s.grains = 1;
  s.sieve = false;
  Engine e(s);
  const RunResult r = e.run({.collisions = 1'000'000});
  EXPECT_EQ(r.reason, StopReason::kNoCollisions);
  EXPECT_EQ(r.events, 0u);
  EXPECT_NE(r.message.find("1 grain"), std::string::npos) << r.message;
  // A time limit still runs it.
  EXPECT_EQ(e.run({.duration = 10.0}).reason, StopReason::kTime);
}

TEST(Limits, TwoGrainsThatNeverMeetStopAfterTheGuard) {
  // Two grains moving in parallel with the same velocity in a periodic box:
  // they cross cells forever and never collide.
  Scene s;
  s.domain = DomainKind::kPeriodic;
  s.gravity = {0, 0};
  s.width = s.height = 20;
  s.grains = 2;
  s.sieve = false;
  Engine e(s, {{{-5, 5}, {1.0, 0.3}, 2.0}, {{5, 15}, {1.0, 0.3}, 2.0}});
  const RunResult r = e.run({.collisions = 10, .max_events_without_collision = 1'000'000});
  EXPECT_EQ(r.reason, StopReason::kNoCollisions) << r.message;
  EXPECT_EQ(r.collisions, 0u);
  // Checked every kCheckEvery events: stops within one check of the guard.
  EXPECT_GE(r.events, 1'000'000u);
  EXPECT_LE(r.events, 1'000'000u + 2 * kCheckEvery);
  EXPECT_NE(r.message.find("no pair collision in the last"), std::string::npos) << r.message;
}

TEST(Limits, CpuTimeStopsTheRun) {
  Engine e(load_scene(kChute));
  const RunResult r = e.run({.collisions = 1'000'000'000, .cpu_seconds = 0.3});
  EXPECT_EQ(r.reason, StopReason::kCpuTime);
  EXPECT_GT(r.collisions, 0u);
  EXPECT_LT(r.collisions, 1'000'000'000u);
}

// --- injection at the extremes ------------------------------------------------------

// Runs the chute `s` for `duration` and checks the accounting: every escape is
// followed by an injection or the grain is still waiting; no overlap.
void run_chute_extreme(const Scene& s, double duration, bool expect_waits) {
  Engine e(s);
  Tally tally;
  e.attach(&tally);
  const RunResult r = e.run({.events = 3'000'000, .duration = duration});
  const Counters& c = e.counters();
  std::printf("%s: reason %s, t = %g, %llu collisions, %llu escapes, %llu injections, %llu waits, %zu waiting\n",
              s.name.c_str(), stop_reason_name(r.reason), r.time, static_cast<unsigned long long>(c.collisions),
              static_cast<unsigned long long>(c.sieve_escapes), static_cast<unsigned long long>(tally.injections),
              static_cast<unsigned long long>(c.injection_waits), e.waiting_grains());
  EXPECT_TRUE(r.reason == StopReason::kTime || r.reason == StopReason::kEvents) << r.message;
  EXPECT_EQ(e.grains(), static_cast<std::size_t>(s.grains));
  EXPECT_EQ(c.sieve_escapes, tally.injections + e.waiting_grains());
  if (expect_waits) {
    EXPECT_GT(c.injection_waits, 0u);
  }
  const Snapshot snap = e.snapshot();
  std::size_t below = 0;
  for (std::size_t i = 0; i < snap.r.size(); ++i) {
    if (snap.r[i].y < 0) {
      ++below;
      EXPECT_EQ(norm2(snap.v[i]), 0.0);
    }
  }
  EXPECT_EQ(below, e.waiting_grains());
  EXPECT_GT(min_contact_ratio(snap), 1.0 - 1e-10);
}

Scene chute_with(double mu, double mu_wall, double p, double g) {
  Scene s = load_scene(kChute);
  s.mu = mu;
  s.mu_wall = mu_wall;
  s.p = p;
  s.gravity = {0, -g};
  s.name = "mu " + std::to_string(mu) + " mu_wall " + std::to_string(mu_wall) + " p " + std::to_string(p) + " g " +
           std::to_string(g);
  return s;
}

TEST(Injection, OpenFloorWaitsInsteadOfFailing) { run_chute_extreme(chute_with(0.9, 0.9, 0.0, 1.0), 40.0, true); }
TEST(Injection, NearlyElasticGrains) { run_chute_extreme(chute_with(0.999, 0.9, 0.5, 1.0), 30.0, false); }
TEST(Injection, ElasticWalls) { run_chute_extreme(chute_with(0.9, 1.0, 0.5, 1.0), 30.0, false); }
// mu = 0.1: the TC model keeps it running (making about half of the
// collisions elastic, which the summary reports); without a model the chute
// collapses within the first time unit, and the detector says so.
TEST(Injection, VeryInelasticGrainsRunWithTheTcModel) {
  run_chute_extreme(chute_with(0.1, 0.9, 0.5, 1.0), 30.0, false);
}
TEST(Injection, VeryInelasticGrainsWithoutAModelCollapse) {
  Scene s = chute_with(0.1, 0.9, 0.5, 1.0);
  s.collapse_model = CollapseModel::kNone;
  Engine e(s);
  const RunResult r = e.run({.events = 3'000'000, .duration = 30.0});
  EXPECT_EQ(r.reason, StopReason::kCollapse) << r.message;
  EXPECT_LT(r.time, 5.0);
  EXPECT_NE(r.message.find("collisions.collapse_model"), std::string::npos) << r.message;
}
TEST(Injection, StrongGravityUnscaled) { run_chute_extreme(chute_with(0.9, 0.9, 0.5, 100.0), 4.0, false); }

TEST(Injection, WaitingGrainsRestartBitIdentically) {
  Scene s = chute_with(0.9, 0.9, 0.0, 1.0);
  Engine straight(s), first(s);
  ASSERT_EQ(first.run({.duration = 25.0}).reason, StopReason::kTime);
  ASSERT_GT(first.waiting_grains(), 0u) << "the test needs grains waiting at the checkpoint";
  const fs::path ck = temp_path("ck.h5");
  granular::write_checkpoint(first, ck.string());
  Engine resumed = granular::read_checkpoint(ck.string());
  fs::remove(ck);
  EXPECT_EQ(resumed.waiting_grains(), first.waiting_grains());
  ASSERT_EQ(straight.run({.duration = 25.0}).reason, StopReason::kTime);
  EXPECT_EQ(straight.state_hash(), first.state_hash());
  straight.run({.events = 300'000});
  resumed.run({.events = 300'000});
  EXPECT_EQ(straight.state_hash(), resumed.state_hash());
  EXPECT_EQ(straight.counters().injection_waits, resumed.counters().injection_waits);
}

// --- the lattice ----------------------------------------------------------------------

TEST(Lattice, MonodisperseRowsDoNotTouch) {
  Scene s = load_scene(kChute);
  s.eps_d = 0.0;
  Engine e(s);
  const Snapshot snap = e.snapshot();
  EXPECT_GE(min_contact_ratio(snap), 1.05 - 1e-12);
  for (std::size_t i = 0; i < snap.r.size(); ++i) {
    EXPECT_GE(0.5 * s.width - std::abs(snap.r[i].x) - snap.radius[i], 0.05 - 1e-12);
    EXPECT_GE(snap.r[i].y - snap.radius[i], 0.05 - 1e-12);
  }
  const RunResult r = e.run({.collisions = 200'000});
  EXPECT_EQ(r.reason, StopReason::kCollisions) << r.message;
}

TEST(Lattice, TooManyGrainsAtMinimumSpacingSuggestsWhatCanChange) {
  Scene s = load_scene(kChute);
  s.grains = 4000;  // passes the area check (docs/scenes.md), not the lattice
  try {
    Engine e(s);
    FAIL() << "expected a SceneError";
  } catch (const SceneError& err) {
    const std::string m = err.what();
    EXPECT_NE(m.find("lattice sites fit"), std::string::npos) << m;
    EXPECT_EQ(m.find("lower the spacing"), std::string::npos) << m;
    EXPECT_NE(m.find("at its minimum 1"), std::string::npos) << m;
  }
}

// --- precision over long runs -------------------------------------------------------

TEST(Precision, ElasticClosedChuteDissipatesExactlyNothing) {
  Scene s = load_scene(kChute);
  s.grains = 400;
  s.mu = 1.0;
  s.mu_wall = 1.0;
  s.p = 1.0;  // every floor hit reflected: nothing leaves
  Engine e(s);
  e.run({.collisions = 500'000});
  EXPECT_EQ(e.counters().energy_dissipated, 0.0);
}

TEST(Precision, DissipationSumIsCompensated) {
  // The engine's dissipation counter (pair and wall losses of the shipped
  // chute) against the same losses summed in extended precision (x87 long
  // double, 64-bit mantissa): the compensated sum agrees to a few units of
  // double rounding of the total, where a plain sum of ~3e6 terms drifts by
  // ~sqrt(n) of them.
  Engine e(load_scene(kChute));
  Tally tally;
  e.attach(&tally);
  e.run({.collisions = 2'000'000});
  const long double ref = tally.pair_loss + tally.wall_loss;
  const double got = e.counters().energy_dissipated;
  ASSERT_GT(ref, 0.0L);
  EXPECT_LE(std::abs(static_cast<long double>(got) - ref), 4.0L * std::numeric_limits<double>::epsilon() * ref)
      << "relative error " << static_cast<double>((got - ref) / ref);
}

TEST(Precision, TcModelIsTheSameAtTimeTenToTheTen) {
  // The TC model and the collapse detector compare times on the shifted
  // clock: the same state with its clock origin moved to t = 1e10 (where an
  // absolute time has a resolution of 2e-6, coarser than tc = 1e-4 / 50)
  // follows exactly the same trajectory.
  Scene s = load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/box-inelastic.toml");
  s.tc = 1e-4;
  s.mu_wall = 0.7;  // as in collision_rule_test's BoxUnderGravityWithTcModel, which does not collapse
  Engine e(s);
  ASSERT_NE(e.run({.events = 200'000}).reason, StopReason::kCollapse);
  // The clock origin moved through the state seam (a checkpoint edited in
  // place would fail its checksum).
  EngineState moved = e.capture_state();
  moved.t_offset = 1e10;
  Engine near = Engine::restore(e.scene(), e.capture_state(), "near"),
         far = Engine::restore(e.scene(), std::move(moved), "far");
  ASSERT_GT(far.time(), 1e10);
  near.run({.events = 300'000});
  far.run({.events = 300'000});
  EXPECT_GT(near.counters().elastic_by_model, e.counters().elastic_by_model);
  EXPECT_EQ(near.counters().elastic_by_model, far.counters().elastic_by_model);
  const Snapshot sn = near.snapshot(), sf = far.snapshot();
  ASSERT_EQ(sn.r.size(), sf.r.size());
  for (std::size_t i = 0; i < sn.r.size(); ++i) {
    EXPECT_EQ(sn.r[i].x, sf.r[i].x) << i;
    EXPECT_EQ(sn.v[i].y, sf.v[i].y) << i;
  }
}

// The energy of a closed elastic gas under each impulse rule (docs/physics.md,
// "Rounding in the collision rule"): 100 grains, periodic, eta = 0.4, 3e6
// collisions. Along the unit normal q = d/|d| every collision gains on
// average a fraction of a unit of rounding of its m vn^2 / 2 (|q|^2 - 1 is
// biased: an independent check of the arithmetic alone over 1e7 random
// collisions gave +0.35 eps), so the drift grows linearly and is positive:
// measured 2.8e-18 per collision (~8e-12 here, 2.8e-10 at 1e8). Along d the
// same check gives no bias (< 5e-4 eps); a 1e8-collision run drifted 3.6e-13
// (docs/extremes.md), i.e. ~1e-14 at 3e6. The bound 1e-12 is 100x that and
// 8x below the biased rule's drift.
double elastic_gas_drift(std::uint64_t rule, std::uint64_t collisions) {
  Scene s = load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/periodic-elastic.toml");
  s.grains = 100;
  s.width = 28.0;
  s.height = 28.0;
  EngineState st = Engine(s).capture_state();
  EXPECT_EQ(st.impulse_rule, 0u) << "an engine built from a scene uses the unit normal";
  st.impulse_rule = rule;
  Engine e = Engine::restore(s, st, "drift test");
  const double k0 = e.kinetic_energy();
  EXPECT_EQ(e.run({.collisions = collisions}).reason, StopReason::kCollisions);
  return (e.kinetic_energy() - k0) / k0;
}

TEST(Precision, UnbiasedImpulseRuleRemovesTheLinearEnergyDrift) {
  const double along_q = elastic_gas_drift(0, 3'000'000);
  const double along_d = elastic_gas_drift(1, 3'000'000);
  std::printf("relative energy drift after 3e6 collisions: along q %.3e, along d %.3e\n", along_q, along_d);
  EXPECT_GT(along_q, 3e-12) << "the bias of the unit-normal rule (the diagnosis) did not show";
  // Measured along d on this scene: 1.6e-14 (docs/extremes.md). The bound
  // leaves a factor ~6 for other compilers' rounding of the same arithmetic,
  // and stays ~80 times below the drift along q.
  EXPECT_LT(std::abs(along_d), 1e-13);
}

// collisions.impulse_rule chooses the rule from the scene: the engine built
// from it is the engine built from the default scene with its state switched
// to the rule (the same trajectory, bit for bit: the rule only enters the
// collisions, and both engines start from the same predictions).
TEST(Precision, SceneKeyChoosesTheImpulseRule) {
  // set_scene_keys edits the scene's TOML text, so every change goes through it.
  const Scene file = load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/periodic-elastic.toml");
  const std::vector<std::string> small = {"grains.count=100", "domain.width=28.0", "domain.height=28.0"};
  const Scene s = set_scene_keys(file, small);
  std::vector<std::string> with_rule = small;
  with_rule.push_back("collisions.impulse_rule=unbiased");
  const Scene unbiased = set_scene_keys(file, with_rule);
  ASSERT_EQ(unbiased.impulse_rule, ImpulseRule::kUnbiased);
  Engine direct(unbiased);
  EXPECT_EQ(direct.capture_state().impulse_rule, 1u);
  EngineState st = Engine(s).capture_state();
  st.impulse_rule = 1;
  Engine patched = Engine::restore(s, st, "patched state");
  EXPECT_EQ(patched.scene().impulse_rule, ImpulseRule::kUnbiased) << "the scene reports the state's rule";
  ASSERT_EQ(direct.run({.collisions = 200'000}).reason, StopReason::kCollisions);
  ASSERT_EQ(patched.run({.collisions = 200'000}).reason, StopReason::kCollisions);
  EXPECT_EQ(direct.state_hash(), patched.state_hash());
  // A state keeps its rule when restored with a scene that says otherwise.
  Engine kept = Engine::restore(s, direct.capture_state(), "unbiased state");
  EXPECT_EQ(kept.capture_state().impulse_rule, 1u);
  // An unknown name is refused naming the key and the choices.
  try {
    (void)set_scene_keys(s, {"collisions.impulse_rule=exact"});
    FAIL() << "expected a refusal";
  } catch (const SceneError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("impulse_rule"), std::string::npos) << m;
    EXPECT_NE(m.find("unbiased"), std::string::npos) << m;
  }
}

TEST(Precision, UnknownImpulseRuleIsRefused) {
  const Scene s = load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/periodic-elastic.toml");
  EngineState st = Engine(s).capture_state();
  st.impulse_rule = 7;
  try {
    Engine::restore(s, st, "edited.h5");
    FAIL() << "expected a refusal";
  } catch (const std::exception& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("edited.h5"), std::string::npos) << m;
    EXPECT_NE(m.find("impulse_rule = 7"), std::string::npos) << m;
  }
}

}  // namespace
