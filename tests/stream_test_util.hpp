// Shared parts of the event-stream tests (stream_writer_test.cpp,
// stream_reader_test.cpp, stream_replay_test.cpp; one binary, stream_test):
// an observer that captures everything it is given, bit-for-bit comparisons
// of events and samples, the one long recording the comparisons are made
// against (a W = 50 chute run of 10^6 collisions recorded in the full float64,
// full float32 and minimal profiles at once), small streams, and the test's
// temporary directory (removed at the end).
#pragma once

#include <bit>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "granular/granular.hpp"
#include "granular/stream.hpp"

namespace stream_test {

using namespace granular;
namespace fs = std::filesystem;

inline const std::string kTool = GRANULAR_BINARY_DIR "/tools/granular";
inline const std::string kChute = GRANULAR_SOURCE_DIR "/data/scenes/chute-w50-mu0.9-p0.5.toml";

// The test's own directory under the system's temporary one (one per process).
fs::path temp_dir();
std::string temp_path(const std::string& name);

inline bool same(double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); }
inline bool same(Vec2 a, Vec2 b) { return same(a.x, b.x) && same(a.y, b.y); }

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
  std::vector<RestChange> rests;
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
  void on_rest(const RestChange& e) override {
    rows.push_back({EventKind::kRest, static_cast<std::uint32_t>(rests.size())});
    rests.push_back(e);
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
    c.asleep.assign(s.asleep.begin(), s.asleep.end());
    return c;
  }
};

bool same_pair(const PairCollision& a, const PairCollision& b);
bool same_wall(const WallCollision& a, const WallCollision& b);
bool same_sieve(const SieveEvent& a, const SieveEvent& b);
bool same_injection(const Injection& a, const Injection& b);
bool same_rest(const RestChange& a, const RestChange& b);

// Compares `got`'s events with `want`'s rows [first, first + got.rows.size()),
// bit for bit; returns "" or the first difference.
std::string compare_events(const Capture& want, std::size_t first, const Capture& got);

// Largest difference between two samples' positions and velocities, relative
// to max(1, |value|).
double sample_difference(const Snapshot& a, const Snapshot& b);

bool same_snapshot(const Snapshot& a, const Snapshot& b);

// --- the shared recording: one online run, three streams ---------------------------

inline constexpr std::uint64_t kCollisions = 1'000'000;
inline constexpr std::uint64_t kChunk = 200'000;  // run() calls: keyframes at their ends
inline constexpr double kSampleInterval = 0.5;

struct Recorded {
  Capture online;
  std::string full, full32, minimal;
  std::uint64_t rows = 0;
};

// The recording, made on first use (about 10^6 collisions; shared by the tests
// of one process).
const Recorded& recorded();

// A small stream (40 000 collisions of the chute, 4096-row chunks), for tests
// that need no comparison with a long run, and for damaging.
std::string small_stream(const std::string& name, const RecorderOptions& o = {});

}  // namespace stream_test
