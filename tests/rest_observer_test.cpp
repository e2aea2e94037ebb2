// Resting grains seen by observers (docs/physics.md "Grains at rest",
// docs/estimators.md "With resting grains"): the RestChange records (a sleep
// after the record of the event that made the grain calm, a wake before the
// pair record of the hit that woke it), the estimators' view of a rested pile
// (velocity 0, the density where the grains lie), the energy estimator's
// balance with its rest term, estimators across a checkpoint taken with
// grains asleep, and `granular run --estimators --record` with rest on: the
// online results equal `granular estimate` on the recorded stream (full and
// minimal profiles) bit for bit. Every run is bounded by an event limit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "cli_test_util.hpp"
#include "estimator_test_util.hpp"
#include "granular/checkpoint.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/granular.hpp"
#include "granular/io/results.hpp"
#include "granular/stream.hpp"
#include "rest_test_util.hpp"
#include "stream_test_util.hpp"

namespace {

using namespace granular;
using namespace granular::estimators;
namespace fs = std::filesystem;

const std::string kBox = std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/box-inelastic.toml";

fs::path temp_path(const std::string& name) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return fs::temp_directory_path() /
         ("granular-rest-obs-" + std::to_string(getpid()) + "-" + info->name() + "-" + name);
}

// A loose pile of 60 slowly moving grains in a box 20 wide (diameters 1.9 to
// 2.02: a monodisperse pile makes slots one diameter wide), the pile of
// tests/rest_test.cpp's dropped-grain test (tests/rest_test_util.hpp).
Engine pile_engine() { return Engine(granular::test::pile_box(40, 60), granular::test::loose_pile()); }

RunResult run_to_rest(Engine& e, std::uint64_t max_events) {
  RunLimits lim;
  lim.events = max_events;
  lim.until_rest = true;
  return e.run(lim);
}

const NamedArray& array(const std::vector<NamedArray>& a, const std::string& name) {
  for (const NamedArray& x : a) {
    if (x.name == name) return x;
  }
  throw std::runtime_error("no array " + name);
}

double sum_of(const std::vector<NamedArray>& state, const std::string& name, std::size_t comps = 1,
              std::size_t comp = 0) {
  double s = 0;
  const NamedArray& a = array(state, name);
  for (std::size_t k = comp; k < a.f64.size(); k += comps) s += a.f64[k];
  return s;
}

// Every record in delivery order, and the rule checked as they arrive.
struct Order : Observer {
  std::uint32_t wants() const override { return kPairEvents | kWallEvents | kSieveEvents | kRestEvents; }
  std::vector<std::uint8_t> asleep;
  std::uint64_t sleeps = 0, wakes = 0, obstacle_hits = 0, bad = 0, wake_then_pair = 0;
  bool last_was_wake = false;
  std::uint32_t woken = 0;
  double t_wake = -1;
  void on_attach(const Scene& /*scene*/, const Sample& s) override {
    asleep.assign(s.r.size(), 0);
    if (!s.asleep.empty()) asleep.assign(s.asleep.begin(), s.asleep.end());
  }
  void on_rest(const RestChange& e) override {
    if (e.asleep) {
      ++sleeps;
      bad += asleep[e.id] != 0;  // asleep twice
    } else {
      ++wakes;
      bad += asleep[e.id] == 0 || e.v_before.x != 0.0 || e.v_before.y != 0.0;
      t_wake = e.time;
    }
    asleep[e.id] = e.asleep ? 1 : 0;
    last_was_wake = !e.asleep;
    woken = e.id;
  }
  void on_pair(const PairCollision& e) override {
    // A resting grain in a pair record is the fixed side of an obstacle hit:
    // velocity 0 before and after.
    if (asleep[e.i] != 0) ++bad;
    if (asleep[e.j] != 0) {
      ++obstacle_hits;
      bad += e.v2_before.x != 0.0 || e.v2_before.y != 0.0 || e.v2_after.x != 0.0 || e.v2_after.y != 0.0;
    }
    if (last_was_wake && e.time == t_wake) ++wake_then_pair;
    last_was_wake = false;
  }
  void on_wall(const WallCollision& e) override {
    bad += asleep[e.id] != 0;
    last_was_wake = false;
  }
  void on_sieve(const SieveEvent& e) override {
    bad += asleep[e.id] != 0;
    last_was_wake = false;
  }
};

TEST(RestObserver, RecordsFollowTheEngineInEventOrder) {
  Engine e(set_scene_keys(load_scene(kBox), {"rest.enabled=true"}));
  Order o;
  e.attach(&o);
  RunLimits lim;
  lim.events = 400'000;
  e.run(lim);
  const Counters& c = e.counters();
  ASSERT_GT(c.rest_sleeps, 0u);
  EXPECT_EQ(o.sleeps, c.rest_sleeps);
  EXPECT_EQ(o.wakes, c.rest_wakes);
  EXPECT_EQ(o.bad, 0u);
  EXPECT_GT(o.obstacle_hits, 0u);
  // Every grain's state as the records say equals the engine's.
  const Snapshot s = e.snapshot();
  ASSERT_EQ(s.asleep.size(), s.r.size());
  for (std::size_t i = 0; i < s.r.size(); ++i) EXPECT_EQ(o.asleep[i], s.asleep[i]) << "grain " << i;
  if (c.rest_wakes > 0) {
    EXPECT_GT(o.wake_then_pair, 0u);  // a wake by a hit comes before the hit's record
  }
}

// --- the estimators' view -----------------------------------------------------------------

TEST(RestObserver, ProfilesOfARestedPileHaveZeroVelocityAndTheGrainsDensity) {
  Engine e = pile_engine();
  ASSERT_EQ(run_to_rest(e, 20'000'000).reason, StopReason::kAtRest);
  auto p = make_estimator("profiles", e.scene(), {{"cells", "4,8"}, {"window", "1"}});
  e.attach(p.get());
  RunLimits lim;
  lim.duration = 10.0;  // nothing moves: no event at all
  const RunResult r = e.run(lim);
  EXPECT_EQ(r.events, 0u);
  const std::vector<NamedArray> res = p->values();
  const NamedArray& rho = array(res, "density");
  const NamedArray& u = array(res, "velocity");
  const NamedArray& xf = array(res, "x_faces");
  const NamedArray& yf = array(res, "y_faces");
  const std::size_t nx = xf.f64.size() - 1, ny = yf.f64.size() - 1;
  ASSERT_EQ(rho.f64.size(), nx * ny);
  // Expected: the grains' centres counted in each cell (from the engine's
  // snapshot), times the mass, per cell area.
  std::vector<double> count(nx * ny, 0.0);
  const Snapshot s = e.snapshot();
  for (const Vec2& c : s.r) {
    const auto ix = std::upper_bound(xf.f64.begin(), xf.f64.end(), c.x) - xf.f64.begin() - 1;
    const auto iy = std::upper_bound(yf.f64.begin(), yf.f64.end(), c.y) - yf.f64.begin() - 1;
    ASSERT_TRUE(ix >= 0 && iy >= 0 && std::size_t(ix) < nx && std::size_t(iy) < ny);
    count[std::size_t(iy) * nx + std::size_t(ix)] += 1.0;
  }
  const double area = (xf.f64[1] - xf.f64[0]) * (yf.f64[1] - yf.f64[0]);
  for (std::size_t c = 0; c < nx * ny; ++c) {
    EXPECT_NEAR(rho.f64[c], e.scene().mass * count[c] / area, 1e-12) << "cell " << c;
    if (count[c] > 0) {
      EXPECT_EQ(u.f64[2 * c], 0.0) << "cell " << c;
      EXPECT_EQ(u.f64[2 * c + 1], 0.0) << "cell " << c;
    }
  }
}

TEST(RestObserver, EnergyBalanceClosesWithTheRestTerm) {
  Engine e = pile_engine();
  const double ke0 = e.kinetic_energy();
  auto en = make_estimator("energy", e.scene(), {{"cells", "4,8"}, {"window", "2"}});
  e.attach(en.get());
  ASSERT_EQ(run_to_rest(e, 20'000'000).reason, StopReason::kAtRest);
  EXPECT_EQ(e.kinetic_energy(), 0.0);
  const std::vector<NamedArray> st = en->state();
  const Vec2 g = e.scene().gravity;
  // Over the whole box (faces inside cancel; nothing is injected or escapes):
  // KE(end) - KE(start) = g . int P dt - losses + walls - put to rest.
  const double work = g.x * sum_of(st, "momentum_time", 2, 0) + g.y * sum_of(st, "momentum_time", 2, 1);
  const double loss = sum_of(st, "loss"), walls = sum_of(st, "wall_work"), rest = sum_of(st, "rest_energy");
  const Counters& c = e.counters();
  // The rest term is the engine's removed energy (velocities tracked by the
  // estimator between events: equal to rounding).
  EXPECT_NEAR(rest, c.energy_removed_by_rest, 1e-12 * c.energy_removed_by_rest);
  EXPECT_GT(rest, 0.0);
  // Rounding: the terms are sums of ~1e5 numbers of the order of ke0.
  const double scale = std::abs(work) + loss + std::abs(walls) + rest + ke0;
  EXPECT_NEAR(work - loss + walls - rest, 0.0 - ke0, 1e-11 * scale)
      << "work " << work << " loss " << loss << " walls " << walls << " rest " << rest << " ke0 " << ke0;
  // Without the rest term the balance would be off by the energy put to rest.
  EXPECT_GT(rest, 1e3 * 1e-11 * scale);
}

// The rows of window index `k` and after of every per-window array of an
// estimator's state (row-major, the window first), by name.
std::vector<std::pair<std::string, std::vector<double>>> windows_from(const std::vector<NamedArray>& st, double k) {
  const NamedArray& idx = array(st, "window_index");
  const std::size_t nw = idx.i64.size();
  std::vector<std::pair<std::string, std::vector<double>>> out;
  for (const NamedArray& a : st) {
    if (a.integer || a.shape.empty() || a.shape[0] != nw || a.name == "observed_time") continue;
    const std::size_t row = a.f64.size() / nw;
    std::vector<double> v;
    for (std::size_t w = 0; w < nw; ++w) {
      if (static_cast<double>(idx.i64[w]) >= k)
        v.insert(v.end(), a.f64.begin() + w * row, a.f64.begin() + (w + 1) * row);
    }
    out.emplace_back(a.name, std::move(v));
  }
  return out;
}

TEST(RestObserver, EstimatorsResumedFromACheckpointWithGrainsAsleepFollowTheUninterruptedRun) {
  const Scene s = set_scene_keys(load_scene(kBox), {"rest.enabled=true"});
  const Options opt{{"cells", "3,6"}, {"window", "1"}};
  Engine a(s);
  std::vector<std::unique_ptr<Estimator>> whole;
  for (const char* n : {"profiles", "energy"}) whole.push_back(make_estimator(n, s, opt));
  for (auto& x : whole) a.attach(x.get());
  RunLimits step;
  step.duration = 1.0;
  step.events = 5'000'000;
  double t1 = 0.0;
  while (a.resting_grains() < 40 && t1 < 100.0) {
    ASSERT_EQ(a.run(step).reason, StopReason::kTime);
    t1 += 1.0;
  }
  ASSERT_EQ(a.time(), t1);  // a window boundary (window 1)
  ASSERT_GE(a.resting_grains(), 40u);
  ASSERT_LT(a.resting_grains(), a.grains());
  const fs::path ck = temp_path("ck.h5");
  write_checkpoint(a, ck.string());
  Engine b = read_checkpoint(ck.string());
  fs::remove(ck);
  std::vector<std::unique_ptr<Estimator>> resumed;
  for (const char* n : {"profiles", "energy"}) resumed.push_back(make_estimator(n, s, opt));
  for (auto& x : resumed) b.attach(x.get());
  RunLimits more;
  more.duration = 4.0;
  more.events = 5'000'000;
  a.run(more);
  b.run(more);
  ASSERT_EQ(b.state_hash(), a.state_hash());
  // The windows from the checkpoint on: the same sums, to the rounding of
  // flights split at the checkpoint's time (the uninterrupted estimator walks
  // a flight across it in one piece). An estimator that took the resting
  // grains for falling ones would lose their mass below the floor.
  for (std::size_t k = 0; k < whole.size(); ++k) {
    const auto wa = windows_from(whole[k]->state(), t1), wb = windows_from(resumed[k]->state(), t1);
    ASSERT_EQ(wa.size(), wb.size());
    for (std::size_t f = 0; f < wa.size(); ++f) {
      const std::vector<double>&va = wa[f].second, &vb = wb[f].second;
      ASSERT_EQ(va.size(), vb.size()) << wa[f].first;
      double scale = 0;
      for (double x : va) scale = std::max(scale, std::abs(x));
      for (std::size_t i = 0; i < va.size(); ++i)
        ASSERT_NEAR(vb[i], va[i], 1e-9 * scale) << whole[k]->name() << " " << wa[f].first << "[" << i << "]";
    }
  }
}

// --- event streams -----------------------------------------------------------------------

// Both replays of a stream of a pile that falls asleep and wakes deliver the
// online records bit for bit, rest changes included, from the start and from
// the middle (a keyframe holding resting grains); re-simulation's samples are
// the engine's, resting flags included.
TEST(RestObserver, StreamsRecordRestChangesAndBothReplaysDeliverThem) {
  Engine e(set_scene_keys(load_scene(kBox), {"rest.enabled=true"}));
  const std::string full = temp_path("full.h5").string(), minimal = temp_path("min.h5").string();
  stream_test::Capture online;
  {
    RecorderOptions of;
    of.keyframe_every = 5000;
    Recorder rf(full, e, of);
    RecorderOptions om;
    om.profile = StreamProfile::kMinimal;
    om.keyframe_every = 5000;
    Recorder rm(minimal, e, om);
    e.attach(&rf);
    e.attach(&rm);
    e.attach(&online);
    e.set_sample_interval(0.5);
    RunLimits lim;
    lim.events = 10'000;
    for (int k = 0; k < 20; ++k) e.run(lim);  // keyframes at the ends of run() calls
    rf.close();
    rm.close();
  }
  ASSERT_FALSE(online.rests.empty());
  const std::uint64_t rows = online.rows.size();
  StreamReader fr(full), mr(minimal);
  ASSERT_EQ(fr.info().events, rows);
  EXPECT_EQ(fr.info().rest_changes, online.rests.size());
  EXPECT_TRUE(fr.verify().ok);
  EXPECT_TRUE(mr.verify().ok);
  // A row of the middle, with grains asleep before it.
  std::uint64_t mid = rows / 2;
  for (const stream_test::Row& r : online.rows) {
    if (r.kind == EventKind::kRest && &r - online.rows.data() >= static_cast<std::ptrdiff_t>(rows / 2)) {
      mid = static_cast<std::uint64_t>(&r - online.rows.data()) + 1;
      break;
    }
  }
  for (const std::uint64_t from : {std::uint64_t{0}, mid}) {
    for (const ReplayMode mode : {ReplayMode::kColumns, ReplayMode::kResimulate}) {
      stream_test::Capture got;
      ReplayOptions o;
      o.mode = mode;
      o.range.from_event = from;
      StreamReader& rd = mode == ReplayMode::kColumns ? fr : mr;
      const ReplayResult res = rd.replay({&got}, o);
      ASSERT_FALSE(res.stopped_early) << res.warning;
      ASSERT_EQ(got.rows.size(), rows - from) << replay_mode_name(mode) << " from " << from;
      EXPECT_EQ(stream_test::compare_events(online, from, got), "") << replay_mode_name(mode) << " from " << from;
      ASSERT_EQ(got.attach.asleep.size(), got.attach.r.size()) << replay_mode_name(mode) << " from " << from;
      if (from > 0) {
        EXPECT_GT(std::count(got.attach.asleep.begin(), got.attach.asleep.end(), 1), 0);
      }
    }
  }
  {  // re-simulation's samples are the engine's, bit for bit
    stream_test::Capture got;
    ReplayOptions o;
    o.mode = ReplayMode::kResimulate;
    o.sample_interval = 0.5;
    mr.replay({&got}, o);
    ASSERT_EQ(got.samples.size(), online.samples.size());
    for (std::size_t k = 0; k < got.samples.size(); ++k)
      ASSERT_TRUE(stream_test::same_snapshot(got.samples[k], online.samples[k])) << "sample " << k;
    EXPECT_GT(std::count(got.samples.back().asleep.begin(), got.samples.back().asleep.end(), 1), 0);
  }
  fs::remove(full);
  fs::remove(minimal);
}

// --- granular run --estimators --record with rest on ---------------------------------------

class RestObserverCli : public granular::test::CliTest {
 protected:
  RestObserverCli() : CliTest("granular-rest-obs-cli") {}
};

TEST_F(RestObserverCli, OnlineEstimatorsEqualEstimateOnTheRecordedStream) {
  const std::string est = "--estimators profiles,stress,fabric,energy,free-times --set window=2 --set cells=3,6";
  const std::string run = "run '" + kBox + "' --scene-set rest.enabled=true --events 3e5 -q " + est;
  granular::test::Result r =
      granular(run + " --out '" + path("online.h5") + "' --record '" + path("full.h5") + "' --profile full");
  ASSERT_EQ(r.rc, 0) << r.out << r.err;
  r = granular(run + " --out '" + path("online2.h5") + "' --record '" + path("min.h5") + "' --profile minimal");
  ASSERT_EQ(r.rc, 0) << r.out << r.err;
  {
    StreamReader full(path("full.h5"));
    EXPECT_GT(full.info().rest_changes, 0u);  // the pile's sleeps (and wakes) are in the stream
    EXPECT_TRUE(full.verify().ok);
    StreamReader min(path("min.h5"));
    EXPECT_EQ(min.info().rest_changes, full.info().rest_changes);
    EXPECT_TRUE(min.verify().ok);
  }
  for (const char* f : {"full.h5", "min.h5"}) {
    const std::string out = path(std::string("offline-") + f);
    r = granular("estimate '" + path(f) + "' " + est + " --out '" + out + "'");
    ASSERT_EQ(r.rc, 0) << r.out << r.err;
    for (const char* n : {"profiles", "stress", "fabric", "energy", "free-times"}) {
      const std::string g = std::string("/estimators/") + n;
      granular::estimators::test::expect_close_arrays(io::read_arrays(path("online.h5"), g + "/state"),
                                                      io::read_arrays(out, g + "/state"), 0.0,
                                                      std::string("online vs offline state (") + f + "): " + n);
      granular::estimators::test::expect_close_arrays(io::read_arrays(path("online.h5"), g + "/results"),
                                                      io::read_arrays(out, g + "/results"), 0.0,
                                                      std::string("online vs offline (") + f + "): " + n);
    }
  }
}

// A recording that starts from a checkpoint with grains asleep: the stream's
// /initial/asleep must carry them, or every estimator run on it would fly the
// resting grains under gravity from the first event.
TEST_F(RestObserverCli, RecordingAResumedRunWithGrainsAsleepEqualsTheOnlineEstimates) {
  granular::test::Result r = granular(
      "run '" + kBox + "' --scene-set rest.enabled=true --events 1.5e5 -q --checkpoint '" + path("c.h5") + "'");
  ASSERT_EQ(r.rc, 0) << r.out << r.err;
  ASSERT_GT(read_checkpoint(path("c.h5")).resting_grains(), 0u) << "the checkpoint must hold resting grains";
  const std::string est = "--estimators profiles,energy,free-times --set window=2 --set cells=3,6";
  for (const char* profile : {"full", "minimal"}) {
    const std::string tag = profile;
    r = granular("run --resume '" + path("c.h5") + "' --events 1e5 -q " + est + " --out '" +
                 path("online-" + tag + ".h5") + "' --record '" + path("s-" + tag + ".h5") + "' --profile " + tag);
    ASSERT_EQ(r.rc, 0) << r.out << r.err;
    {
      StreamReader sr(path("s-" + tag + ".h5"));
      EXPECT_TRUE(sr.verify().ok) << tag;
      stream_test::Capture got;
      ReplayOptions o;
      o.mode = tag == "full" ? ReplayMode::kColumns : ReplayMode::kResimulate;
      sr.replay({&got}, o);
      EXPECT_GT(std::count(got.attach.asleep.begin(), got.attach.asleep.end(), 1), 0) << tag << ": /initial/asleep";
    }
    const std::string out = path("offline-" + tag + ".h5");
    r = granular("estimate '" + path("s-" + tag + ".h5") + "' " + est + " --out '" + out + "'");
    ASSERT_EQ(r.rc, 0) << r.out << r.err;
    for (const char* n : {"profiles", "energy", "free-times"}) {
      const std::string g = std::string("/estimators/") + n;
      granular::estimators::test::expect_close_arrays(io::read_arrays(path("online-" + tag + ".h5"), g + "/results"),
                                                      io::read_arrays(out, g + "/results"), 0.0,
                                                      "resumed, online vs offline (" + tag + "): " + n);
    }
  }
}

}  // namespace
