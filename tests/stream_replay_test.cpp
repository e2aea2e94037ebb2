// Event streams, replay (granular/stream.hpp, docs/format.md):
//   - replaying from the columns delivers the engine's event sequence, bit
//     for bit, and samples equal to the engine's to rounding; replaying the
//     minimal stream by re-simulation delivers the identical sequence and the
//     identical samples, bit for bit; float32 streams exactly or rounded;
//   - observers get only the kinds they want; their own errors come through;
//   - ranges (event numbers, times) in both modes, starting from keyframes;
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
#include "stream_test_util.hpp"

namespace {

using namespace stream_test;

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
      case EventKind::kRest:
        t = r.online.rests[row.index].time;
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
