// Shared parts of the event-stream tests: stream_test_util.hpp.

#include "stream_test_util.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace stream_test {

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

namespace {

// Removes the test's directory (a few hundred MB of streams) at the end.
class RemoveTempDir : public ::testing::Environment {
 public:
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(temp_dir(), ec);
  }
};
[[maybe_unused]] ::testing::Environment* const kRemoveTempDir = ::testing::AddGlobalTestEnvironment(new RemoveTempDir);

}  // namespace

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

bool same_rest(const RestChange& a, const RestChange& b) {
  return same(a.time, b.time) && a.id == b.id && same(a.r, b.r) && same(a.v_before, b.v_before) && a.asleep == b.asleep;
}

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
        case EventKind::kRest:
          ok = same_rest(want.rests[w.index], got.rests[g.index]);
          break;
      }
    }
    if (!ok) return "event " + std::to_string(first + k) + " differs";
  }
  return "";
}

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
  if (!same(a.time, b.time) || a.collisions != b.collisions || a.r.size() != b.r.size() || a.asleep != b.asleep)
    return false;
  for (std::size_t k = 0; k < a.r.size(); ++k) {
    if (!same(a.r[k], b.r[k]) || !same(a.v[k], b.v[k]) || !same(a.radius[k], b.radius[k])) return false;
  }
  return true;
}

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

std::string small_stream(const std::string& name, const RecorderOptions& o) {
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

}  // namespace stream_test
