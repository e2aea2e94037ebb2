// Event streams, the writer (granular/stream.hpp, docs/format.md):
//   - online = offline: every column of the full float64, full float32 and
//     minimal streams of one recorded run read back equals what the engine
//     emitted (float32: the float of it);
//   - crash safety: a real `granular run --record` killed with SIGKILL leaves
//     a readable file whose rows are a prefix of an uninterrupted run, with at
//     least the rows seen flushed before the kill; the file is read while it
//     is being written, too;
//   - the recorder refuses a wrong attachment and bad options;
//   - Python: tests/read_stream.py reads a stream with plain h5py and numpy
//     and gets the values the C++ reader gets.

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

extern char** environ;

namespace {

using namespace stream_test;

const std::string kPython = "/usr/bin/python3";
const std::string kReadStream = GRANULAR_SOURCE_DIR "/tests/read_stream.py";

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
        case EventKind::kRest: {  // (the shared recording's scene has no resting grains)
          const RestChange& e = on.rests[row.index];
          t = e.time;
          i = e.id;
          outcome = e.asleep ? 1 : 0;
          r1 = e.r;
          v1b = e.v_before;
          v1a = {0.0, 0.0};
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

}  // namespace
