// Event streams (granular/stream.hpp, docs/format.md):
//   - online = offline: a W = 50 chute run of 10^6 collisions recorded in the
//     full float64, full float32 and minimal profiles at once; every column
//     read back equals what the engine emitted (float32: the float of it);
//     replaying from the columns delivers the identical event sequence, bit
//     for bit, and samples equal to the engine's to rounding; replaying the
//     minimal stream by re-simulation delivers the identical sequence and the
//     identical samples, bit for bit;
//   - ranges (event numbers, times) in both modes, starting from keyframes;
//   - crash safety: a real `granular run --record` killed with SIGKILL leaves
//     a readable file whose rows are a prefix of an uninterrupted run, with at
//     least the rows seen flushed before the kill; the file is read while it
//     is being written, too;
//   - bad input: truncated, not HDF5, another kind of file, another format
//     version, a dataset missing, a corrupt chunk, an impossible value: one
//     error line naming the file and the object; up_to_last_valid stops at
//     the last valid event instead, and says so;
//   - Python: tests/read_stream.py reads a stream with plain h5py and numpy
//     and gets the values the C++ reader gets;
//   - the tools: granular run --record, granular info, granular replay.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <hdf5.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "granular/checkpoint.hpp"
#include "granular/granular.hpp"
#include "granular/stream.hpp"

extern char** environ;

namespace {

using namespace granular;
namespace fs = std::filesystem;

const std::string kTool = GRANULAR_BINARY_DIR "/tools/granular";
const std::string kChute = GRANULAR_SOURCE_DIR "/data/scenes/chute-w50-mu0.9-p0.5.toml";
const std::string kPython = "/usr/bin/python3";
const std::string kReadStream = GRANULAR_SOURCE_DIR "/tests/read_stream.py";

fs::path temp_dir() {
  static const fs::path dir = [] {
    fs::path d = fs::temp_directory_path() / ("granular-stream-test-" + std::to_string(getpid()));
    fs::remove_all(d);
    fs::create_directories(d);
    return d;
  }();
  return dir;
}
std::string temp_path(const std::string& name) { return (temp_dir() / name).string(); }

// Removes the test's directory (a few hundred MB of streams) at the end.
class RemoveTempDir : public ::testing::Environment {
 public:
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(temp_dir(), ec);
  }
};
[[maybe_unused]] ::testing::Environment* const kRemoveTempDir = ::testing::AddGlobalTestEnvironment(new RemoveTempDir);

bool same(double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); }
bool same(Vec2 a, Vec2 b) { return same(a.x, b.x) && same(a.y, b.y); }

// --- capturing what observers receive ---------------------------------------------

struct Row {
  EventKind kind;
  std::uint32_t index;  // into the vector of its kind
};

struct Capture : Observer {
  std::uint32_t mask = kAllEvents;
  std::vector<PairCollision> pairs;
  std::vector<WallCollision> walls;
  std::vector<SieveEvent> sieves;
  std::vector<Injection> injections;
  std::vector<Row> rows;
  std::vector<Snapshot> samples;
  Snapshot attach;
  int attaches = 0, run_ends = 0;
  double run_end_time = 0;

  std::uint32_t wants() const override { return mask; }
  void on_attach(const Scene&, const Sample& s) override {
    ++attaches;
    attach = copy(s);
  }
  void on_pair(const PairCollision& e) override {
    rows.push_back({EventKind::kPair, static_cast<std::uint32_t>(pairs.size())});
    pairs.push_back(e);
  }
  void on_wall(const WallCollision& e) override {
    rows.push_back({EventKind::kWall, static_cast<std::uint32_t>(walls.size())});
    walls.push_back(e);
  }
  void on_sieve(const SieveEvent& e) override {
    rows.push_back({EventKind::kSieve, static_cast<std::uint32_t>(sieves.size())});
    sieves.push_back(e);
  }
  void on_injection(const Injection& e) override {
    rows.push_back({EventKind::kInjection, static_cast<std::uint32_t>(injections.size())});
    injections.push_back(e);
  }
  void on_sample(const Sample& s) override { samples.push_back(copy(s)); }
  void on_run_end(double t) override {
    ++run_ends;
    run_end_time = t;
  }
  static Snapshot copy(const Sample& s) {
    Snapshot c;
    c.time = s.time;
    c.collisions = s.collisions;
    c.r.assign(s.r.begin(), s.r.end());
    c.v.assign(s.v.begin(), s.v.end());
    c.radius.assign(s.radius.begin(), s.radius.end());
    c.mass.assign(s.mass.begin(), s.mass.end());
    return c;
  }
};

bool same_pair(const PairCollision& a, const PairCollision& b) {
  return same(a.time, b.time) && a.i == b.i && a.j == b.j && same(a.r1, b.r1) && same(a.r2, b.r2) &&
         same(a.v1_before, b.v1_before) && same(a.v2_before, b.v2_before) && same(a.v1_after, b.v1_after) &&
         same(a.v2_after, b.v2_after) && same(a.q, b.q) && same(a.distance, b.distance) &&
         same(a.restitution, b.restitution) && same(a.energy_lost, b.energy_lost);
}
bool same_wall(const WallCollision& a, const WallCollision& b) {
  return same(a.time, b.time) && a.id == b.id && a.wall == b.wall && same(a.r, b.r) && same(a.v_before, b.v_before) &&
         same(a.v_after, b.v_after) && same(a.restitution_t, b.restitution_t);
}
bool same_sieve(const SieveEvent& a, const SieveEvent& b) {
  return same(a.time, b.time) && a.id == b.id && a.outcome == b.outcome && same(a.r, b.r) &&
         same(a.v_before, b.v_before) && same(a.v_after, b.v_after);
}
bool same_injection(const Injection& a, const Injection& b) {
  return same(a.time, b.time) && a.id == b.id && same(a.r, b.r) && same(a.v, b.v) && same(a.radius, b.radius) &&
         same(a.mass, b.mass) && a.attempts == b.attempts;
}

// Compares `got`'s events with `want`'s rows [first, first + got.rows.size()),
// bit for bit; returns "" or the first difference.
std::string compare_events(const Capture& want, std::size_t first, const Capture& got) {
  if (first + got.rows.size() > want.rows.size()) return "more events than expected";
  for (std::size_t k = 0; k < got.rows.size(); ++k) {
    const Row w = want.rows[first + k], g = got.rows[k];
    bool ok = w.kind == g.kind;
    if (ok) {
      switch (w.kind) {
        case EventKind::kPair:
          ok = same_pair(want.pairs[w.index], got.pairs[g.index]);
          break;
        case EventKind::kWall:
          ok = same_wall(want.walls[w.index], got.walls[g.index]);
          break;
        case EventKind::kSieve:
          ok = same_sieve(want.sieves[w.index], got.sieves[g.index]);
          break;
        case EventKind::kInjection:
          ok = same_injection(want.injections[w.index], got.injections[g.index]);
          break;
      }
    }
    if (!ok) return "event " + std::to_string(first + k) + " differs";
  }
  return "";
}

// Largest difference between two samples' positions and velocities, relative
// to max(1, |value|).
double sample_difference(const Snapshot& a, const Snapshot& b) {
  double d = std::abs(a.time - b.time) / std::max(1.0, std::abs(a.time));
  if (a.r.size() != b.r.size()) return INFINITY;
  auto rel = [](double x, double y) { return std::abs(x - y) / std::max(1.0, std::abs(x)); };
  for (std::size_t k = 0; k < a.r.size(); ++k) {
    d = std::max(
        {d, rel(a.r[k].x, b.r[k].x), rel(a.r[k].y, b.r[k].y), rel(a.v[k].x, b.v[k].x), rel(a.v[k].y, b.v[k].y)});
    if (!same(a.radius[k], b.radius[k])) return INFINITY;
  }
  return d;
}

bool same_snapshot(const Snapshot& a, const Snapshot& b) {
  if (!same(a.time, b.time) || a.collisions != b.collisions || a.r.size() != b.r.size()) return false;
  for (std::size_t k = 0; k < a.r.size(); ++k) {
    if (!same(a.r[k], b.r[k]) || !same(a.v[k], b.v[k]) || !same(a.radius[k], b.radius[k])) return false;
  }
  return true;
}

// --- the shared recording: one online run, three streams ---------------------------

constexpr std::uint64_t kCollisions = 1'000'000;
constexpr std::uint64_t kChunk = 200'000;  // run() calls: keyframes at their ends
constexpr double kSampleInterval = 0.5;

struct Recorded {
  Capture online;
  std::string full, full32, minimal;
  std::uint64_t rows = 0;
};

const Recorded& recorded() {
  static const Recorded* r = [] {
    auto* rec = new Recorded;
    rec->full = temp_path("full.h5");
    rec->full32 = temp_path("full32.h5");
    rec->minimal = temp_path("minimal.h5");
    Engine engine(load_scene(kChute));
    RecorderOptions o;
    o.keyframe_every = kChunk;
    Recorder full(rec->full, engine, o);
    o.precision = StreamPrecision::kFloat32;
    Recorder full32(rec->full32, engine, o);
    RecorderOptions om;
    om.profile = StreamProfile::kMinimal;
    om.keyframe_every = kChunk;
    Recorder minimal(rec->minimal, engine, om);
    engine.attach(&full);
    engine.attach(&full32);
    engine.attach(&minimal);
    engine.attach(&rec->online);
    engine.set_sample_interval(kSampleInterval);
    for (std::uint64_t done = 0; done < kCollisions; done += kChunk) {
      const RunResult res = engine.run({.collisions = kChunk});
      if (res.reason != StopReason::kCollisions) throw std::runtime_error("recording run stopped: " + res.message);
    }
    full.close();
    full32.close();
    minimal.close();
    rec->rows = rec->online.rows.size();
    return rec;
  }();
  return *r;
}

// A small stream (40 000 collisions of the chute, 4096-row chunks), for tests
// that need no comparison with a long run, and for damaging.
std::string small_stream(const std::string& name, const RecorderOptions& o = {}) {
  const std::string path = temp_path(name);
  Engine engine(load_scene(kChute));
  RecorderOptions opt = o;
  opt.chunk_rows = 4096;
  Recorder rec(path, engine, opt);
  engine.attach(&rec);
  engine.run({.collisions = 40'000});
  rec.close();
  return path;
}

TEST(OnlineOffline, EveryColumnReadBackEqualsWhatTheEngineEmitted) {
  const Recorded& r = recorded();
  const Capture& on = r.online;
  ASSERT_GE(on.pairs.size(), kCollisions);
  StreamReader full(r.full), f32(r.full32), minimal(r.minimal);
  for (StreamReader* s : {&full, &f32, &minimal}) {
    EXPECT_EQ(s->info().events, r.rows);
    EXPECT_TRUE(s->info().complete);
    EXPECT_EQ(s->info().pairs, on.pairs.size());
    EXPECT_EQ(s->info().walls, on.walls.size());
    EXPECT_EQ(s->info().injections, on.injections.size());
    EXPECT_EQ(s->info().keyframes, kCollisions / kChunk);
    EXPECT_TRUE(same(s->info().time_end, on.run_end_time));
  }
  EXPECT_GT(on.walls.size(), 0u);
  EXPECT_GT(on.injections.size(), 0u);
  EXPECT_EQ(full.info().profile, "full");
  EXPECT_TRUE(full.info().columns_complete);
  EXPECT_FALSE(f32.info().columns_complete);
  EXPECT_EQ(minimal.info().profile, "minimal");
  EXPECT_EQ(minimal.info().columns.size(), 5u);
  EXPECT_TRUE(same_snapshot(full.initial_state(), on.attach));

  const auto f = [](double x) { return static_cast<double>(static_cast<float>(x)); };
  const auto fv = [&](Vec2 v) { return Vec2{f(v.x), f(v.y)}; };
  std::uint64_t bad = 0, bad32 = 0, badmin = 0;
  std::string first_bad;
  for (std::uint64_t a = 0; a < r.rows; a += 100'000) {
    const EventColumns c = full.read(a, 100'000), c32 = f32.read(a, 100'000), cm = minimal.read(a, 100'000);
    ASSERT_EQ(c.count, std::min<std::uint64_t>(100'000, r.rows - a));
    for (std::uint64_t k = 0; k < c.count; ++k) {
      const Row row = on.rows[a + k];
      const auto note = [&](std::uint64_t& counter) {
        if (counter++ == 0 && first_bad.empty()) first_bad = "row " + std::to_string(a + k);
      };
      // What each column must hold for this row (docs/format.md).
      double t = 0;
      std::uint8_t kind = static_cast<std::uint8_t>(row.kind), outcome = 0, wall = 0;
      std::uint32_t i = 0, j = 0;
      const Vec2 nan{NAN, NAN};
      Vec2 r1 = nan, r2 = nan, v1b = nan, v2b = nan, v1a = nan, v2a = nan, q = nan;
      double dist = NAN, rest = NAN, lost = NAN;
      switch (row.kind) {
        case EventKind::kPair: {
          const PairCollision& e = on.pairs[row.index];
          t = e.time;
          i = e.i;
          j = e.j;
          r1 = e.r1;
          r2 = e.r2;
          v1b = e.v1_before;
          v2b = e.v2_before;
          v1a = e.v1_after;
          v2a = e.v2_after;
          q = e.q;
          dist = e.distance;
          rest = e.restitution;
          lost = e.energy_lost;
          break;
        }
        case EventKind::kWall: {
          const WallCollision& e = on.walls[row.index];
          t = e.time;
          i = e.id;
          wall = static_cast<std::uint8_t>(e.wall);
          r1 = e.r;
          v1b = e.v_before;
          v1a = e.v_after;
          rest = e.restitution_t;
          break;
        }
        case EventKind::kSieve: {
          const SieveEvent& e = on.sieves[row.index];
          t = e.time;
          i = e.id;
          outcome = static_cast<std::uint8_t>(e.outcome);
          r1 = e.r;
          v1b = e.v_before;
          v1a = e.v_after;
          break;
        }
        case EventKind::kInjection: {
          const Injection& e = on.injections[row.index];
          t = e.time;
          i = e.id;
          j = e.attempts;
          r1 = e.r;
          v1a = e.v;
          dist = e.radius;
          break;
        }
      }
      const bool ints = c.kind[k] == kind && c.i[k] == i && c.j[k] == j && c.outcome[k] == outcome && c.wall[k] == wall;
      if (!(same(c.time[k], t) && ints && same(c.r1[k], r1) && same(c.r2[k], r2) && same(c.v1_before[k], v1b) &&
            same(c.v2_before[k], v2b) && same(c.v1_after[k], v1a) && same(c.v2_after[k], v2a) && same(c.q[k], q) &&
            same(c.distance[k], dist) && same(c.restitution[k], rest) && same(c.energy_lost[k], lost))) {
        note(bad);
      }
      if (!(same(c32.time[k], t) && c32.kind[k] == kind && c32.i[k] == i && same(c32.r1[k], fv(r1)) &&
            same(c32.v2_after[k], fv(v2a)) && same(c32.q[k], fv(q)) && same(c32.energy_lost[k], f(lost)))) {
        note(bad32);
      }
      if (!(same(cm.time[k], t) && cm.kind[k] == kind && cm.i[k] == i && cm.j[k] == j && cm.outcome[k] == outcome)) {
        note(badmin);
      }
    }
  }
  EXPECT_EQ(bad, 0u) << first_bad;
  EXPECT_EQ(bad32, 0u) << first_bad;
  EXPECT_EQ(badmin, 0u) << first_bad;
  EXPECT_TRUE(minimal.read(0, 10).r1.empty());  // not recorded
}

TEST(OnlineOffline, ReplayFromTheColumnsDeliversTheIdenticalSequence) {
  const Recorded& r = recorded();
  StreamReader s(r.full);
  Capture got;
  const ReplayResult res = s.replay({&got}, {.sample_interval = kSampleInterval});
  EXPECT_EQ(res.mode, ReplayMode::kColumns);
  EXPECT_EQ(res.events(), r.rows);
  ASSERT_EQ(got.rows.size(), r.rows);
  EXPECT_EQ(compare_events(r.online, 0, got), "");
  EXPECT_EQ(got.attaches, 1);
  EXPECT_TRUE(same_snapshot(got.attach, r.online.attach));
  EXPECT_EQ(got.run_ends, 1);
  EXPECT_TRUE(same(got.run_end_time, r.online.run_end_time));
  // Samples are reconstructed from each grain's last event: the engine's to
  // rounding (docs/format.md).
  ASSERT_EQ(got.samples.size(), r.online.samples.size());
  double worst = 0;
  for (std::size_t k = 0; k < got.samples.size(); ++k) {
    EXPECT_EQ(got.samples[k].collisions, r.online.samples[k].collisions) << k;
    worst = std::max(worst, sample_difference(r.online.samples[k], got.samples[k]));
  }
  EXPECT_LT(worst, 1e-12);
  std::printf("[ info     ] largest relative sample difference, columns vs engine: %.3g\n", worst);
  // Unverified checksums (the fast path) change nothing.
  Capture fast;
  s.replay({&fast}, {.verify_checksums = false});
  EXPECT_EQ(fast.rows.size(), r.rows);
  EXPECT_EQ(compare_events(r.online, 0, fast), "");
}

TEST(OnlineOffline, ReplayOfTheMinimalStreamReproducesEverythingBitForBit) {
  const Recorded& r = recorded();
  StreamReader s(r.minimal);
  Capture got;
  const ReplayResult res = s.replay({&got}, {.sample_interval = kSampleInterval});
  EXPECT_EQ(res.mode, ReplayMode::kResimulate);
  ASSERT_EQ(got.rows.size(), r.rows);
  EXPECT_EQ(compare_events(r.online, 0, got), "");
  EXPECT_TRUE(same_snapshot(got.attach, r.online.attach));
  ASSERT_EQ(got.samples.size(), r.online.samples.size());
  for (std::size_t k = 0; k < got.samples.size(); ++k) {
    EXPECT_TRUE(same_snapshot(got.samples[k], r.online.samples[k])) << "sample " << k;
  }
  EXPECT_TRUE(same(got.run_end_time, r.online.run_end_time));
  // From a keyframe in the middle too: the engine's own samples, bit for bit.
  Capture mid;
  const ReplayResult m = s.replay({&mid}, {.range = {.from_event = 450'123}, .sample_interval = kSampleInterval});
  EXPECT_EQ(compare_events(r.online, 450'123, mid), "");
  std::size_t matched = 0;
  for (const Snapshot& want : r.online.samples) {
    if (want.time <= m.time_start) continue;
    ASSERT_LT(matched, mid.samples.size());
    EXPECT_TRUE(same_snapshot(mid.samples[matched], want)) << "sample at t = " << want.time;
    ++matched;
  }
  EXPECT_EQ(matched, mid.samples.size());
  EXPECT_GE(matched, 3u);
  // Columns mode needs the trajectory columns.
  Capture none;
  EXPECT_THROW(s.replay({&none}, {.mode = ReplayMode::kColumns}), StreamError);
}

TEST(OnlineOffline, AFloat32StreamReplaysExactlyOrRoundedAsAsked) {
  const Recorded& r = recorded();
  StreamReader s(r.full32);
  // By default: re-simulation, exact.
  Capture exact;
  EXPECT_EQ(s.replay({&exact}, {.range = {.to_event = 100'000}}).mode, ReplayMode::kResimulate);
  EXPECT_EQ(compare_events(r.online, 0, exact), "");
  // From the columns: the records rounded to float32.
  Capture rounded;
  rounded.mask = kPairEvents;
  EXPECT_EQ(s.replay({&rounded}, {.range = {.to_event = 100'000}, .mode = ReplayMode::kColumns}).mode,
            ReplayMode::kColumns);
  const auto f = [](double x) { return static_cast<double>(static_cast<float>(x)); };
  ASSERT_GT(rounded.pairs.size(), 1000u);
  std::size_t bad = 0;
  for (std::size_t k = 0; k < rounded.pairs.size(); ++k) {
    const PairCollision &g = rounded.pairs[k], &w = r.online.pairs[k];
    if (!same(g.time, w.time) || !same(g.r1, Vec2{f(w.r1.x), f(w.r1.y)}) || !same(g.q, Vec2{f(w.q.x), f(w.q.y)}) ||
        !same(g.energy_lost, f(w.energy_lost))) {
      ++bad;
    }
  }
  EXPECT_EQ(bad, 0u);
}

TEST(Replay, ObserversGetOnlyTheKindsTheyWant) {
  StreamReader s(small_stream("kinds.h5"));
  Capture sieve_only;
  sieve_only.mask = kSieveEvents;
  s.replay({&sieve_only});
  EXPECT_TRUE(sieve_only.pairs.empty());
  EXPECT_TRUE(sieve_only.walls.empty());
  EXPECT_GT(sieve_only.sieves.size(), 0u);
  EXPECT_EQ(sieve_only.attaches, 1);
}

TEST(Replay, AnObserversOwnErrorComesThroughUnchanged) {
  struct Thrower : Observer {
    int n = 0;
    std::uint32_t wants() const override { return kPairEvents; }
    void on_pair(const PairCollision&) override {
      if (++n == 10) throw std::logic_error("the observer's own error");
    }
  };
  const std::string full = small_stream("thrower-full.h5"),
                    minimal = small_stream("thrower-minimal.h5", {.profile = StreamProfile::kMinimal});
  for (const std::string& path : {full, minimal}) {  // from the columns, by re-simulation
    StreamReader s(path);
    Thrower t;
    try {
      s.replay({&t});
      FAIL() << path << ": no error";
    } catch (const StreamError& e) {
      FAIL() << path << ": became a stream error: " << e.what();
    } catch (const std::logic_error& e) {
      EXPECT_STREQ(e.what(), "the observer's own error");
    }
  }
}

// Replays rows [from, to) both ways and checks them against the online run.
void check_range(const ReplayRange& range, std::uint64_t want_from, std::uint64_t want_to) {
  const Recorded& r = recorded();
  Capture cols, resim;
  StreamReader full(r.full), minimal(r.minimal);
  const ReplayResult a = full.replay({&cols}, {.range = range, .sample_interval = 0.02});
  const ReplayResult b = minimal.replay({&resim}, {.range = range, .sample_interval = 0.02});
  EXPECT_EQ(a.mode, ReplayMode::kColumns);
  EXPECT_EQ(b.mode, ReplayMode::kResimulate);
  EXPECT_EQ(a.first_event, want_from);
  EXPECT_EQ(a.end_event, want_to);
  EXPECT_EQ(b.first_event, want_from);
  EXPECT_EQ(b.end_event, want_to);
  ASSERT_EQ(cols.rows.size(), want_to - want_from);
  ASSERT_EQ(resim.rows.size(), want_to - want_from);
  EXPECT_EQ(compare_events(r.online, want_from, cols), "");
  EXPECT_EQ(compare_events(r.online, want_from, resim), "");
  // The two modes agree on the state at the start and on every sample.
  EXPECT_TRUE(same(a.time_start, b.time_start));
  EXPECT_TRUE(same(a.time_end, b.time_end));
  EXPECT_TRUE(same(cols.attach.time, a.time_start));
  EXPECT_LT(sample_difference(cols.attach, resim.attach), 1e-12);
  ASSERT_EQ(cols.samples.size(), resim.samples.size());
  EXPECT_GT(cols.samples.size(), 0u);
  for (std::size_t k = 0; k < cols.samples.size(); ++k) {
    EXPECT_LT(sample_difference(cols.samples[k], resim.samples[k]), 1e-12) << "sample " << k;
    EXPECT_GE(cols.samples[k].time, a.time_start);
    EXPECT_LE(cols.samples[k].time, a.time_end);
  }
  EXPECT_TRUE(same(cols.run_end_time, a.time_end));
}

TEST(Ranges, ByEventNumber) { check_range({.from_event = 450'123, .to_event = 470'000}, 450'123, 470'000); }

TEST(Ranges, ByTime) {
  const Recorded& r = recorded();
  const double t0 = 6.0, t1 = 6.5;
  std::uint64_t from = 0, to = 0;
  for (std::uint64_t k = 0; k < r.rows; ++k) {
    const Row row = r.online.rows[k];
    double t = 0;
    switch (row.kind) {
      case EventKind::kPair:
        t = r.online.pairs[row.index].time;
        break;
      case EventKind::kWall:
        t = r.online.walls[row.index].time;
        break;
      case EventKind::kSieve:
        t = r.online.sieves[row.index].time;
        break;
      case EventKind::kInjection:
        t = r.online.injections[row.index].time;
        break;
    }
    if (t < t0) from = k + 1;
    if (t <= t1) to = k + 1;
  }
  ASSERT_LT(from, to);
  check_range({.from_time = t0, .to_time = t1}, from, to);
}

TEST(Ranges, EmptyRangesDeliverTheStartAndTheEnd) {
  StreamReader full(small_stream("empty-ranges.h5"));
  const std::uint64_t rows = full.info().events;
  for (const ReplayRange& range :
       {ReplayRange{.to_event = 0}, ReplayRange{.from_event = rows}, ReplayRange{.from_time = 1e9}}) {
    Capture c;
    const ReplayResult res = full.replay({&c}, {.range = range});
    EXPECT_EQ(c.rows.size(), 0u);
    EXPECT_EQ(res.events(), 0u);
    EXPECT_EQ(c.attaches, 1);
    EXPECT_EQ(c.run_ends, 1);
  }
  Capture c;
  EXPECT_THROW(full.replay({&c}, {.range = {.from_event = rows + 1}}), StreamError);
}

// --- crash safety ---------------------------------------------------------------

pid_t spawn(const std::vector<std::string>& args, const std::string& out) {
  std::vector<char*> argv;
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&fa, 2, out.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  pid_t pid = -1;
  if (posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ) != 0) pid = -1;
  posix_spawn_file_actions_destroy(&fa);
  return pid;
}

TEST(CrashSafety, AKilledRunLeavesEveryFlushedRow) {
  const std::string path = temp_path("killed.h5");
  constexpr std::uint64_t kFlush = 10'000;
  const pid_t pid = spawn({kTool, "run", kChute, "--collisions", "1e9", "--quiet", "--record", path, "--flush-every",
                           std::to_string(kFlush)},
                          temp_path("killed.log"));
  ASSERT_GT(pid, 0);
  // Wait for several flushes, reading the stream while it is being written.
  std::uint64_t seen = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  bool replayed_live = false;
  while (seen < 6 * kFlush && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    try {
      StreamReader live(path);
      EXPECT_FALSE(live.info().complete);
      seen = std::max(seen, live.info().events);
      if (!replayed_live && live.info().events >= 2 * kFlush) {
        Capture c;
        const ReplayResult res = live.replay({&c});
        EXPECT_FALSE(res.stream_complete);
        EXPECT_EQ(c.rows.size(), live.info().events);
        replayed_live = true;
      }
    } catch (const StreamError&) {
      // not created yet (or still in its set-up phase)
    }
  }
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status)) << "the run ended on its own";
  ASSERT_GE(seen, 6 * kFlush) << "the run did not get far enough in 60 s";
  EXPECT_TRUE(replayed_live);

  StreamReader s(path);
  const std::uint64_t rows = s.info().events;
  EXPECT_FALSE(s.info().complete);
  EXPECT_GE(rows, seen);         // nothing flushed before the kill is lost
  EXPECT_EQ(rows % kFlush, 0u);  // rows are declared a flush at a time
  const StreamCheck check = s.verify();
  EXPECT_TRUE(check.ok) << (check.problems.empty() ? "" : check.problems.front());

  // The rows are a prefix of an uninterrupted run with the same seed.
  Engine engine(load_scene(kChute));
  Capture straight;
  engine.attach(&straight);
  while (straight.rows.size() < rows) engine.run({.collisions = 10'000});
  Capture got;
  const ReplayResult res = s.replay({&got});
  EXPECT_FALSE(res.stream_complete);
  ASSERT_EQ(got.rows.size(), rows);
  EXPECT_EQ(compare_events(straight, 0, got), "");
}

// --- bad input -----------------------------------------------------------------

// Expects opening (or replaying) `path` to fail with one line naming the
// file and containing `what`.
void expect_stream_error(const std::string& path, const std::string& what, bool on_open = true) {
  try {
    StreamReader s(path);
    ASSERT_FALSE(on_open) << path << " opened";
    Capture c;
    s.replay({&c});
    FAIL() << path << ": replay succeeded, expected an error containing '" << what << "'";
  } catch (const StreamError& e) {
    const std::string m = e.what();
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
    EXPECT_EQ(m.rfind(path + ": ", 0), 0u) << m;
    EXPECT_NE(m.find(what), std::string::npos) << m;
  }
}

void set_attr_int2(const std::string& path, const char* object, const char* name, int a, int b) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  const hid_t o = H5Oopen(f, object, H5P_DEFAULT);
  const hid_t at = H5Aopen(o, name, H5P_DEFAULT);
  const int v[2] = {a, b};
  EXPECT_GE(H5Awrite(at, H5T_NATIVE_INT, v), 0);
  H5Aclose(at);
  H5Oclose(o);
  H5Fclose(f);
}

TEST(BadInput, MissingTruncatedTextAndOtherFiles) {
  const std::string good = small_stream("good.h5");
  expect_stream_error(temp_path("no-such.h5"), "cannot open (no such file)");
  // Truncated: the first half of the bytes.
  const std::string truncated = temp_path("truncated.h5");
  fs::copy_file(good, truncated, fs::copy_options::overwrite_existing);
  fs::resize_file(truncated, fs::file_size(good) / 2);
  expect_stream_error(truncated, "cannot open (truncated or corrupt HDF5 file)");
  // Not HDF5.
  const std::string text = temp_path("text.h5");
  std::ofstream(text) << "time kind i j\n0 0 1 2\n";
  expect_stream_error(text, "not an HDF5 file");
  // A checkpoint.
  const std::string checkpoint = temp_path("checkpoint.h5");
  granular::write_checkpoint(Engine(load_scene(kChute)), checkpoint);
  expect_stream_error(checkpoint, "this is a checkpoint, not an event stream: `granular run --resume");
  // Another HDF5 file.
  const std::string other = temp_path("other.h5");
  {
    const hid_t f = H5Fcreate(other.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    const hid_t g = H5Gcreate2(f, "data", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    H5Gclose(g);
    H5Fclose(f);
  }
  expect_stream_error(other, "not a granular stream (no /h5md group");
  // The good one is fine.
  StreamReader s(good);
  EXPECT_TRUE(s.verify().ok);
}

// A stream whose superblock still says it is open for writing (here: the
// image of a file open read-write, taken before its close; found by
// tests/fuzz/fuzz_stream). Opening falls back to SWMR reading, where HDF5
// retried the metadata read 100 times with growing sleeps: `granular info`
// sat in nanosleep for minutes. Now a few attempts, then the refusal.
TEST(BadInput, AFileStillFlaggedOpenForWritingIsRefusedAtOnce) {
  const std::string good = small_stream("flag-source.h5");
  std::vector<char> bytes;
  {
    std::ifstream in(good, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  const std::string flagged = temp_path("flagged.h5");
  {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    H5Pset_fapl_core(fapl, 1 << 20, 0);
    H5Pset_file_image(fapl, bytes.data(), bytes.size());
    const hid_t f = H5Fopen("flag-image.h5", H5F_ACC_RDWR, fapl);
    H5Pclose(fapl);
    ASSERT_GE(f, 0);
    const ssize_t n = H5Fget_file_image(f, nullptr, 0);
    ASSERT_GT(n, 0);
    std::vector<char> image(static_cast<std::size_t>(n));
    ASSERT_EQ(H5Fget_file_image(f, image.data(), image.size()), n);
    H5Fclose(f);
    std::ofstream(flagged, std::ios::binary).write(image.data(), n);
  }
  const auto t0 = std::chrono::steady_clock::now();
  expect_stream_error(flagged, "cannot open (truncated or corrupt HDF5 file)");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(seconds, 10.0) << "opening a flagged file took " << seconds << " s";
}

TEST(BadInput, WrongVersionMissingDatasetAndWrongCreator) {
  const std::string v3 = small_stream("v3.h5");
  set_attr_int2(v3, "/h5md/modules/granular_events", "version", 3, 0);
  expect_stream_error(v3, "/h5md/modules/granular_events: format version 3.0 not supported");

  const std::string missing = small_stream("missing.h5");
  {
    const hid_t f = H5Fopen(missing.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    ASSERT_GE(f, 0);
    EXPECT_GE(H5Ldelete(f, "/events/time", H5P_DEFAULT), 0);
    H5Fclose(f);
  }
  expect_stream_error(missing, "/events/time: dataset missing");

  const std::string lammps = small_stream("lammps.h5");
  {
    const hid_t f = H5Fopen(lammps.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    const hid_t g = H5Gopen2(f, "/h5md/creator", H5P_DEFAULT);
    H5Adelete(g, "name");
    const hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, 7);
    const hid_t sp = H5Screate(H5S_SCALAR);
    const hid_t a = H5Acreate2(g, "name", t, sp, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, t, "lammps");
    H5Aclose(a);
    H5Sclose(sp);
    H5Tclose(t);
    H5Gclose(g);
    H5Fclose(f);
  }
  expect_stream_error(lammps, "not a granular stream (h5md/creator name is 'lammps'");
}

// The file offset and size of the chunk of /events/<column> that starts at `row`.
std::pair<haddr_t, hsize_t> chunk_location(const std::string& path, const std::string& column, hsize_t row) {
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  const hid_t d = H5Dopen2(f, ("/events/" + column).c_str(), H5P_DEFAULT);
  const hsize_t offset[2] = {row, 0};
  unsigned mask = 0;
  haddr_t addr = 0;
  hsize_t size = 0;
  H5Dget_chunk_info_by_coord(d, offset, &mask, &addr, &size);
  H5Dclose(d);
  H5Fclose(f);
  return {addr, size};
}

void damage(const std::string& path, haddr_t at, std::size_t n) {
  std::fstream io(path, std::ios::in | std::ios::out | std::ios::binary);
  io.seekp(static_cast<std::streamoff>(at));
  for (std::size_t k = 0; k < n; ++k) io.put(static_cast<char>(0xA5 ^ k));
}

TEST(BadInput, ACorruptChunkIsAnErrorOrAnAnnouncedStop) {
  for (int compression : {0, 1}) {
    SCOPED_TRACE("compression " + std::to_string(compression));
    const std::string path =
        small_stream("corrupt" + std::to_string(compression) + ".h5", {.compression = compression});
    const std::uint64_t rows = StreamReader(path).info().events;
    // Damage the third chunk of v2_after (rows 8192..12287).
    const auto [at, size] = chunk_location(path, "v2_after", 8192);
    ASSERT_GT(size, 100u);
    damage(path, at + size / 2, 16);
    expect_stream_error(path, "/events/v2_after: rows 8192..", false);
    StreamReader s(path);
    const StreamCheck check = s.verify();
    EXPECT_FALSE(check.ok);
    ASSERT_FALSE(check.problems.empty());
    EXPECT_NE(check.problems.front().find("/events/v2_after"), std::string::npos) << check.problems.front();
    // Asked for: everything up to the last valid event, and a warning.
    Capture c;
    const ReplayResult res = s.replay({&c}, {.up_to_last_valid = true});
    EXPECT_TRUE(res.stopped_early);
    EXPECT_EQ(res.end_event, 8192u);
    EXPECT_EQ(c.rows.size(), 8192u);
    EXPECT_NE(res.warning.find("up to the last valid event"), std::string::npos) << res.warning;
    EXPECT_LT(res.end_event, rows);
    // granular info: the report, then one error line, exit 1.
    const std::string err = temp_path("info.err");
    const int status = std::system(("'" + kTool + "' info '" + path + "' >/dev/null 2>'" + err + "'").c_str());
    EXPECT_EQ(WEXITSTATUS(status), 1);
    std::ifstream in(err);
    std::string line, rest;
    std::getline(in, line);
    EXPECT_EQ(line.rfind("granular info: " + path, 0), 0u) << line;
    EXPECT_FALSE(std::getline(in, rest)) << rest;
  }
}

TEST(BadInput, AnImpossibleValueNamesTheEvent) {
  const std::string path = small_stream("impossible.h5");
  {
    const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    const hid_t d = H5Dopen2(f, "/events/kind", H5P_DEFAULT);
    const hid_t fs = H5Dget_space(d);
    const hsize_t at[1] = {1234}, one[1] = {1};
    H5Sselect_hyperslab(fs, H5S_SELECT_SET, at, nullptr, one, nullptr);
    const hid_t ms = H5Screate_simple(1, one, nullptr);
    const std::uint8_t nine = 9;
    EXPECT_GE(H5Dwrite(d, H5T_NATIVE_UINT8, ms, fs, H5P_DEFAULT, &nine), 0);
    H5Sclose(ms);
    H5Sclose(fs);
    H5Dclose(d);
    H5Fclose(f);
  }
  expect_stream_error(path, "/events: event 1234: kind 9 is not 0..3", false);
  StreamReader s(path);
  Capture c;
  const ReplayResult res = s.replay({&c}, {.up_to_last_valid = true});
  EXPECT_TRUE(res.stopped_early);
  EXPECT_EQ(c.rows.size(), 1234u);
  // Re-simulation notices it too: the stream no longer follows from its state.
  Capture r;
  try {
    s.replay({&r}, {.mode = ReplayMode::kResimulate});
    FAIL() << "re-simulation accepted a modified stream";
  } catch (const StreamError& e) {
    EXPECT_NE(std::string(e.what()).find("event 1234: re-simulation gives"), std::string::npos) << e.what();
  }
}

TEST(BadInput, TheRecorderRefusesAWrongAttachmentAndBadOptions) {
  Engine a(load_scene(kChute)), b(load_scene(kChute));
  b.run({.collisions = 100});
  Recorder rec(temp_path("wrong.h5"), a);
  EXPECT_THROW(b.attach(&rec), StreamError);
  EXPECT_THROW(Recorder(temp_path("bad.h5"), a, {.columns = {"nonsense"}}), StreamError);
  EXPECT_THROW(Recorder(temp_path("bad.h5"), a, {.compression = 12}), StreamError);
  EXPECT_THROW(Recorder(temp_path("no/such/dir/x.h5"), a), StreamError);
}

// --- Python -----------------------------------------------------------------------

TEST(Python, H5pyReadsWhatTheReaderReads) {
  if (std::system((kPython + " -c 'import h5py, numpy' 2>/dev/null").c_str()) != 0) {
    GTEST_SKIP() << kPython << " has no h5py/numpy (Debian: python3-h5py)";
  }
  const std::string path = small_stream("python.h5");
  const std::string out = temp_path("python.json");
  ASSERT_EQ(std::system((kPython + " '" + kReadStream + "' '" + path + "' '" + out + "'").c_str()), 0);
  std::ifstream in(out);
  const nlohmann::json j = nlohmann::json::parse(in);
  StreamReader s(path);
  s.verify();
  const StreamInfo& info = s.info();
  const EventColumns c = s.read(0, info.events);
  EXPECT_EQ(j["rows"].get<std::uint64_t>(), info.events);
  EXPECT_EQ(j["complete"].get<int>(), 1);
  EXPECT_EQ(j["creator"].get<std::string>(), info.creator);
  EXPECT_EQ(j["h5md_version"], nlohmann::json::array({1, 1}));
  EXPECT_EQ(j["format_version"], nlohmann::json::array({info.version_major, info.version_minor}));
  EXPECT_EQ(j["profile"].get<std::string>(), info.profile);
  EXPECT_EQ(j["precision"].get<std::string>(), "float64");
  EXPECT_EQ(j["time_unit"].get<std::string>(), "time");
  EXPECT_EQ(j["r1_unit"].get<std::string>(), "length");
  EXPECT_EQ(j["columns"].size(), info.columns.size());
  EXPECT_EQ(j["kind_counts"], nlohmann::json::array({info.pairs, info.walls,
                                                     info.sieve_reflections + info.sieve_escapes, info.injections}));
  EXPECT_EQ(j["sieve_escapes"].get<std::uint64_t>(), info.sieve_escapes);
  const std::uint64_t p = j["first_pair_row"].get<std::uint64_t>();
  ASSERT_LT(p, c.count);
  EXPECT_EQ(c.kind[p], 0);
  const auto& fp = j["first_pair"];
  EXPECT_TRUE(same(fp["time"].get<double>(), c.time[p]));
  EXPECT_EQ(fp["i"].get<std::uint32_t>(), c.i[p]);
  EXPECT_EQ(fp["j"].get<std::uint32_t>(), c.j[p]);
  EXPECT_TRUE(same(Vec2{fp["r1"][0].get<double>(), fp["r1"][1].get<double>()}, c.r1[p]));
  EXPECT_TRUE(same(Vec2{fp["v2_after"][0].get<double>(), fp["v2_after"][1].get<double>()}, c.v2_after[p]));
  EXPECT_TRUE(same(Vec2{fp["q"][0].get<double>(), fp["q"][1].get<double>()}, c.q[p]));
  EXPECT_TRUE(same(fp["energy_lost"].get<double>(), c.energy_lost[p]));
  const std::uint64_t w = j["first_wall_row"].get<std::uint64_t>();
  EXPECT_EQ(c.kind[w], 1);
  EXPECT_EQ(j["first_wall_id"].get<int>(), c.wall[w]);
  EXPECT_TRUE(j["first_wall_r2_is_nan"].get<bool>());
  EXPECT_TRUE(same(j["last_time"].get<double>(), c.time.back()));
  EXPECT_TRUE(j["time_non_decreasing"].get<bool>());
  double lost = 0;
  for (std::uint64_t k = 0; k < c.count; ++k) {
    if (c.kind[k] == 0) lost += c.energy_lost[k];
  }
  EXPECT_NEAR(j["energy_lost_sum"].get<double>(), lost, 1e-9 * lost);
  const Snapshot initial = s.initial_state();
  EXPECT_TRUE(same(j["initial_time"].get<double>(), initial.time));
  EXPECT_TRUE(
      same(Vec2{j["initial_position_7"][0].get<double>(), j["initial_position_7"][1].get<double>()}, initial.r[7]));
  EXPECT_TRUE(same(j["initial_radius_7"].get<double>(), initial.radius[7]));
  EXPECT_TRUE(same(j["scene_mu"].get<double>(), info.scene.mu));
  EXPECT_EQ(j["scene_text"].get<std::string>(), info.scene.text);
  // docs/format.md's positions_at(f, T) gives the state replay starts from at T.
  Capture at;
  s.replay({&at}, {.range = {.from_time = j["state_time"].get<double>()}, .mode = ReplayMode::kColumns});
  ASSERT_EQ(j["state_r"].size(), at.attach.r.size());
  double worst = 0;
  for (std::size_t k = 0; k < at.attach.r.size(); ++k) {
    for (int d = 0; d < 2; ++d) {
      const double pr = j["state_r"][k][d].get<double>(), pv = j["state_v"][k][d].get<double>();
      const double cr = d == 0 ? at.attach.r[k].x : at.attach.r[k].y, cv = d == 0 ? at.attach.v[k].x : at.attach.v[k].y;
      worst = std::max(
          {worst, std::abs(pr - cr) / std::max(1.0, std::abs(cr)), std::abs(pv - cv) / std::max(1.0, std::abs(cv))});
    }
  }
  EXPECT_LT(worst, 1e-12);
  ASSERT_EQ(j["index_rows"].size(), info.index_entries);
  for (std::size_t k = 0; k < info.index_entries; ++k)
    EXPECT_EQ(j["index_rows"][k].get<std::uint64_t>(), k * info.index_every);
}

// --- the tools ------------------------------------------------------------------------

struct Tool {
  int rc = -1;
  std::string out, err;
};

Tool granular_tool(const std::string& args) {
  const std::string out = temp_path("tool.out"), err = temp_path("tool.err");
  const int status = std::system(("'" + kTool + "' " + args + " >'" + out + "' 2>'" + err + "' </dev/null").c_str());
  Tool t;
  t.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream o(out), e(err);
  std::stringstream so, se;
  so << o.rdbuf();
  se << e.rdbuf();
  t.out = so.str();
  t.err = se.str();
  return t;
}

TEST(Tools, RecordInfoReplay) {
  const std::string full = temp_path("cli-full.h5"), minimal = temp_path("cli-min.h5");
  const std::string summary = temp_path("cli-run.json");
  Tool t = granular_tool("run " + kChute + " --transient 20000 --collisions 50000 --record '" + full +
                         "' --profile full --summary '" + summary + "'");
  ASSERT_EQ(t.rc, 0) << t.err;
  EXPECT_NE(t.out.find("record:"), std::string::npos) << t.out;
  std::ifstream sin(summary);
  const nlohmann::json run = nlohmann::json::parse(sin);
  // No --profile: the default is the minimal one.
  t = granular_tool("run " + kChute + " --transient 20000 --collisions 50000 --record '" + minimal +
                    "' --flush-every 1e4 --quiet");
  ASSERT_EQ(t.rc, 0) << t.err;

  t = granular_tool("info '" + full + "' --json");
  ASSERT_EQ(t.rc, 0) << t.err;
  const nlohmann::json info = nlohmann::json::parse(t.out);
  EXPECT_EQ(info["integrity"], "ok");
  EXPECT_EQ(info["complete"], true);
  EXPECT_EQ(info["pairs"], run["collisions"]);
  EXPECT_EQ(info["events"], run["record_events"]);
  EXPECT_EQ(info["walls"], run["wall_collisions"]);
  EXPECT_EQ(info["sieve_escapes"], run["sieve_escapes"]);
  EXPECT_DOUBLE_EQ(info["time_start"].get<double>(), run["time_start"].get<double>());
  EXPECT_DOUBLE_EQ(info["time_end"].get<double>(), run["time_end"].get<double>());
  EXPECT_EQ(info["columns"].size(), 16u);
  EXPECT_GT(info["bytes_per_event"].get<double>(), 100.0);
  t = granular_tool("info '" + minimal + "'");
  ASSERT_EQ(t.rc, 0) << t.err;
  EXPECT_NE(t.out.find("integrity:         ok"), std::string::npos) << t.out;
  EXPECT_NE(t.out.find("minimal"), std::string::npos) << t.out;

  // The same events, from the columns and by re-simulation: one digest.
  std::string digest;
  for (const std::string& args : {"'" + full + "'", "'" + full + "' --mode resimulate", "'" + minimal + "'"}) {
    const std::string js = temp_path("cli-replay.json");
    t = granular_tool("replay " + args + " --summary '" + js + "'");
    ASSERT_EQ(t.rc, 0) << args << ": " << t.err;
    std::ifstream in(js);
    const nlohmann::json r = nlohmann::json::parse(in);
    EXPECT_EQ(r["pairs"], run["collisions"]) << args;
    EXPECT_NEAR(r["energy_dissipated"].get<double>(), run["energy_dissipated"].get<double>(),
                1e-9 * run["energy_dissipated"].get<double>());
    if (digest.empty()) digest = r["event_digest"];
    EXPECT_EQ(r["event_digest"], digest) << args;
  }
  t = granular_tool("replay '" + full + "' --from-event 1000 --to-event 2000 --sample-interval 0.1 --json");
  EXPECT_EQ(t.rc, 2);  // no such option: one line
  t = granular_tool("replay '" + full + "' --from-event 1000 --to-event 2000 --sample-interval 0.01");
  ASSERT_EQ(t.rc, 0) << t.err;
  EXPECT_NE(t.out.find("1000 (rows 1000..1999)"), std::string::npos) << t.out;

  // Usage errors: exit 2, one line.
  for (const std::string& args : std::vector<std::string>{
           "run " + kChute + " --profile minimal", "run " + kChute + " --record x.h5 --profile tiny",
           "run " + kChute + " --record x.h5 --columns r1,nonsense", "info", "replay"}) {
    t = granular_tool(args);
    EXPECT_EQ(t.rc, 2) << args << "\n" << t.err;
    EXPECT_EQ(std::count(t.err.begin(), t.err.end(), '\n'), 1) << args << "\n" << t.err;
  }
  // A file that is not a stream: exit 1, one line naming it.
  const std::string text = temp_path("cli-text.h5");
  std::ofstream(text) << "hello\n";
  for (const std::string cmd : {"info", "replay"}) {
    t = granular_tool(cmd + " '" + text + "'");
    EXPECT_EQ(t.rc, 1) << t.err;
    EXPECT_EQ(t.err, "granular " + cmd + ": " + text + ": not an HDF5 file\n");
  }
}

}  // namespace
