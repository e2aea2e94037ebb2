// Hostile and unlucky inputs (docs/reliability.md): every writer against a
// full file system keeps the old file byte for byte; SIGINT / SIGTERM end a
// run cleanly; resolutions and counts are bounded at load; numbers are parsed
// strictly. Runs the built `granular` binary.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/mount.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "granular/atomic_file.hpp"
#include "granular/engine.hpp"
#include "granular/scene.hpp"
#include "granular/stream.hpp"

extern char** environ;

namespace {

namespace fs = std::filesystem;

const std::string kTool = GRANULAR_BINARY_DIR "/tools/granular";
const std::string kBox = GRANULAR_SOURCE_DIR "/data/scenes/box-inelastic.toml";
const std::string kChute = GRANULAR_SOURCE_DIR "/data/scenes/chute-w50-mu0.9-p0.5.toml";

struct Result {
  int rc = -1;
  std::string out, err;
};

std::string slurp(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void put(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out << bytes;
  ASSERT_TRUE(out.good()) << path;
}

class Tool : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("granular-reliability-" + std::to_string(getpid()) + "-" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (mounted_) umount2(disk().c_str(), MNT_DETACH);
    fs::remove_all(dir_);
  }

  fs::path path(const std::string& name) const { return dir_ / name; }
  fs::path disk() const { return dir_ / "disk"; }

  // Runs `granular ARGS` with stdout and stderr captured (outside the disk
  // under test, so that they are never lost to it).
  Result granular(const std::string& args) const {
    const fs::path out = path("stdout.txt"), err = path("stderr.txt");
    const std::string command =
        "'" + kTool + "' " + args + " >'" + out.string() + "' 2>'" + err.string() + "' </dev/null";
    const int status = std::system(command.c_str());
    Result r;
    r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    r.out = slurp(out);
    r.err = slurp(err);
    return r;
  }

  // A 64 KiB tmpfs at disk(); false (the test skips) where mounting is not
  // permitted (not root, or no CAP_SYS_ADMIN in a container).
  bool mount_small_disk() {
    fs::create_directories(disk());
    if (mount("tmpfs", disk().c_str(), "tmpfs", 0, "size=64k") != 0) {
      mount_error_ = std::strerror(errno);
      return false;
    }
    mounted_ = true;
    return true;
  }

  // Fills the disk to the last byte.
  void fill_disk() const {
    const int fd = open((disk() / "filler").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ASSERT_GE(fd, 0);
    const std::vector<char> block(512, 'x');
    while (write(fd, block.data(), block.size()) > 0) {
    }
    std::vector<char> byte(1, 'x');
    while (write(fd, byte.data(), 1) > 0) {
    }
    close(fd);
  }

  // The writer refused cleanly: exit 1, one line naming the file and the
  // cause, the old bytes intact, no temporary left behind.
  void expect_kept(const Result& r, const fs::path& file, const std::string& old) const {
    EXPECT_EQ(r.rc, 1) << r.err;
    // The last line of stderr is the error (tradeoff prints its progress before it).
    std::string last = r.err.substr(0, r.err.size() - (r.err.ends_with('\n') ? 1 : 0));
    last = last.substr(last.rfind('\n') == std::string::npos ? 0 : last.rfind('\n') + 1);
    EXPECT_NE(last.find(file.string() + ": no space left on device"), std::string::npos) << r.err.substr(0, 400);
    EXPECT_EQ(r.err.find("HDF5"), std::string::npos) << r.err.substr(0, 400);
    EXPECT_EQ(slurp(file), old) << file << " was changed";
    EXPECT_FALSE(fs::exists(file.string() + ".tmp")) << "temporary left behind";
  }

  fs::path dir_;
  bool mounted_ = false;
  std::string mount_error_;
};

#define NEED_SMALL_DISK()                                                 \
  if (!mount_small_disk())                                                \
  GTEST_SKIP() << "cannot mount a 64 KiB tmpfs to fill (" << mount_error_ \
               << "; needs root): the full-disk writers are not tested here"

// An old file of some size, distinct from anything the tools write.
std::string old_bytes(const std::string& tag) {
  std::string s = "old " + tag + " file\n";
  for (int i = 0; i < 200; ++i) s += static_cast<char>(i);
  return s;
}

// --- full disk ---------------------------------------------------------------------

TEST_F(Tool, ReplaceFileOnAFullDiskKeepsTheOldFile) {
  NEED_SMALL_DISK();
  const fs::path file = disk() / "a.json";
  const std::string old = old_bytes("a");
  put(file, old);
  fill_disk();
  try {
    granular::replace_file(file.string(), std::string(100000, 'n'));
    FAIL() << "no error on a full disk";
  } catch (const granular::FileWriteError& e) {
    EXPECT_EQ(std::string(e.what()).rfind(file.string() + ": no space left on device", 0), 0u) << e.what();
  }
  EXPECT_EQ(slurp(file), old);
  EXPECT_FALSE(fs::exists(file.string() + ".tmp"));
}

TEST_F(Tool, ReplaceFileReplacesWhenThereIsRoom) {
  const fs::path file = path("b.txt");
  put(file, "old");
  granular::replace_file(file.string(), "new contents\n");
  EXPECT_EQ(slurp(file), "new contents\n");
  EXPECT_FALSE(fs::exists(file.string() + ".tmp"));
  // A directory that does not exist: the message names the file and the cause.
  try {
    granular::replace_file(path("no/such/dir/c.txt").string(), "x");
    FAIL() << "no error for a missing directory";
  } catch (const granular::FileWriteError& e) {
    EXPECT_NE(std::string(e.what()).find("c.txt: no such file or directory"), std::string::npos) << e.what();
  }
}

TEST_F(Tool, RunResultsCheckpointAndSummaryOnAFullDisk) {
  NEED_SMALL_DISK();
  const fs::path results = disk() / "r.h5", checkpoint = disk() / "c.h5", summary = disk() / "s.json";
  put(results, old_bytes("results"));
  put(checkpoint, old_bytes("checkpoint"));
  put(summary, old_bytes("summary"));
  fill_disk();
  Result r = granular("run '" + kBox + "' -n 2000 -q -e stress,free-times --out '" + results.string() + "'");
  expect_kept(r, results, old_bytes("results"));
  r = granular("run '" + kBox + "' -n 2000 -q --checkpoint '" + checkpoint.string() + "'");
  expect_kept(r, checkpoint, old_bytes("checkpoint"));
  r = granular("run '" + kBox + "' -n 2000 -q --summary '" + summary.string() + "'");
  expect_kept(r, summary, old_bytes("summary"));
}

TEST_F(Tool, ReplaySummaryFitAndPlanJsonOnAFullDisk) {
  // Inputs written where there is room.
  const std::string stream = path("run.h5").string(), results = path("res.h5").string();
  ASSERT_EQ(granular("run '" + kBox + "' -n 2000 -q --record '" + stream + "'").rc, 0);
  ASSERT_EQ(granular("run '" + kBox + "' -n 20000 -q -e energy --set window=1 --out '" + results + "'").rc, 0);
  NEED_SMALL_DISK();
  const fs::path summary = disk() / "replay.json", fit = disk() / "fit.json", plan = disk() / "plan.json";
  put(summary, old_bytes("replay"));
  put(fit, old_bytes("fit"));
  put(plan, old_bytes("plan"));
  fill_disk();
  Result r = granular("replay '" + stream + "' --quiet --summary '" + summary.string() + "'");
  expect_kept(r, summary, old_bytes("replay"));
  // fit writes its JSON before saying that this file holds nothing it can fit.
  r = granular("fit '" + results + "' --quick --json '" + fit.string() + "'");
  expect_kept(r, fit, old_bytes("fit"));
  r = granular("plan '" + results + "' --all --json '" + plan.string() + "'");
  expect_kept(r, plan, old_bytes("plan"));
}

TEST_F(Tool, TradeoffOnAFullDiskKeepsItsOldFiles) {
  NEED_SMALL_DISK();
  const fs::path out = disk() / "trade";
  fs::create_directories(out);
  put(out / "tradeoff.json", old_bytes("tradeoff"));
  put(out / "steady.h5", old_bytes("steady"));
  fill_disk();
  // The steady state (a checkpoint) is the first file it writes.
  const Result r =
      granular("tradeoff '" + kBox + "' --knob tc=0,1e-4 --time 1 --transient 1000 --at 30 -o '" + out.string() + "'");
  expect_kept(r, out / "steady.h5", old_bytes("steady"));
  EXPECT_EQ(slurp(out / "tradeoff.json"), old_bytes("tradeoff"));
}

TEST_F(Tool, ReportTableOnAFullDiskKeepsTheOldTable) {
  NEED_SMALL_DISK();
  const fs::path table = disk() / "table.json";
  put(table, old_bytes("table"));
  fill_disk();
  // The report's own writer (tools/report/report.py replace_file), as main() calls it for table.json.
  const std::string script =
      "import sys; sys.path.insert(0, '" GRANULAR_SOURCE_DIR
      "/tools/report'); import report\n"
      "try:\n    report.replace_file(sys.argv[1], 'x' * 100000)\n"
      "except report.ReportError as e:\n    print('granular report:', e, file=sys.stderr); sys.exit(1)\n";
  put(path("t.py"), script);
  const std::string command = "MPLBACKEND=Agg /usr/bin/python3 '" + path("t.py").string() + "' '" + table.string() +
                              "' 2>'" + path("err.txt").string() + "'";
  const int status = std::system(command.c_str());
  Result r;
  r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.err = slurp(path("err.txt"));
  expect_kept(r, table, old_bytes("table"));
}

// --- signals -------------------------------------------------------------------------

pid_t spawn(const std::vector<std::string>& args, const std::string& log) {
  std::vector<char*> argv;
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&fa, 2, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  pid_t pid = -1;
  if (posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ) != 0) pid = -1;
  posix_spawn_file_actions_destroy(&fa);
  return pid;
}

// Waits at most `seconds` for the process; its wait status, or -1 (then it is killed).
int wait_for(pid_t pid, int seconds) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
  int status = 0;
  while (std::chrono::steady_clock::now() < deadline) {
    if (waitpid(pid, &status, WNOHANG) == pid) return status;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(pid, SIGKILL);
  waitpid(pid, &status, 0);
  return -1;
}

// Waits until the stream being recorded has `rows` events flushed (false after 60 s).
bool wait_for_rows(const std::string& stream, std::uint64_t rows) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    try {
      if (granular::StreamReader(stream).info().events >= rows) return true;
    } catch (const granular::StreamError&) {
      // not created yet
    }
  }
  return false;
}

// Waits until the process has a handler installed for `sig` (the SigCgt mask
// of /proc/PID/status), at most 60 s: a fixed sleep raced the start-up of a
// process on a loaded machine.
bool wait_for_handler(pid_t pid, int sig) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (std::chrono::steady_clock::now() < deadline) {
    std::ifstream in("/proc/" + std::to_string(pid) + "/status");
    for (std::string line; std::getline(in, line);) {
      if (line.rfind("SigCgt:", 0) != 0) continue;
      const unsigned long long mask = std::stoull(line.substr(7), nullptr, 16);
      if (mask & (1ULL << (sig - 1))) return true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return false;
}

// SIGTERM (143) and SIGINT (130) while recording and measuring: the run stops
// at the next chunk, the stream is closed (complete), the results, checkpoint
// and summary are written, and the summary says "interrupted".
TEST_F(Tool, ASignalStopsARecordedRunCleanly) {
  for (const int sig : {SIGTERM, SIGINT}) {
    const std::string tag = sig == SIGTERM ? "term" : "int";
    const std::string stream = path(tag + ".h5").string(), summary = path(tag + ".json").string();
    const std::string results = path(tag + "-r.h5").string(), checkpoint = path(tag + "-c.h5").string();
    const pid_t pid =
        spawn({kTool, "run", kChute, "--collisions", "1e9", "--quiet", "--record", stream, "--flush-every", "10000",
               "--summary", summary, "--checkpoint", checkpoint, "-e", "profiles", "--out", results},
              path(tag + ".log").string());
    ASSERT_GT(pid, 0);
    ASSERT_TRUE(wait_for_rows(stream, 30000)) << "the run did not get going in 60 s";
    kill(pid, sig);
    const int status = wait_for(pid, 60);
    ASSERT_NE(status, -1) << "the run did not stop within 60 s of the signal";
    ASSERT_TRUE(WIFEXITED(status)) << "killed by signal " << WTERMSIG(status);
    EXPECT_EQ(WEXITSTATUS(status), 128 + sig);
    const std::string log = slurp(path(tag + ".log"));
    EXPECT_NE(log.find(std::string("interrupted by ") + (sig == SIGTERM ? "SIGTERM" : "SIGINT")), std::string::npos)
        << log;

    const Result info = granular("info '" + stream + "'");
    EXPECT_EQ(info.rc, 0) << info.err;
    EXPECT_NE(info.out.find("(complete)"), std::string::npos) << info.out;
    const nlohmann::json j = nlohmann::json::parse(slurp(summary));
    EXPECT_EQ(j["stop_reason"], "interrupted");
    EXPECT_GT(j["collisions"].get<std::uint64_t>(), 0u);
    EXPECT_EQ(j["record_events"], granular::StreamReader(stream).info().events);
    // The checkpoint resumes and the results file reads.
    EXPECT_EQ(granular("run --resume '" + checkpoint + "' -n 1000 -q").rc, 0);
    EXPECT_EQ(granular("plan '" + results + "' --all").rc, 0);
  }
}

// A second signal kills at once: both arrive while the process is stopped,
// the first (SIGINT) is handled and puts SIGTERM back to its default action.
TEST_F(Tool, ASecondSignalKillsAtOnce) {
  const pid_t pid = spawn({kTool, "run", kChute, "--collisions", "1e9", "--quiet"}, path("run.log").string());
  ASSERT_GT(pid, 0);
  ASSERT_TRUE(wait_for_handler(pid, SIGINT)) << "the run did not install its signal handlers in 60 s";
  kill(pid, SIGSTOP);
  kill(pid, SIGINT);
  kill(pid, SIGTERM);
  kill(pid, SIGCONT);
  const int status = wait_for(pid, 30);
  ASSERT_NE(status, -1);
  ASSERT_TRUE(WIFSIGNALED(status)) << "exited with " << WEXITSTATUS(status);
  EXPECT_EQ(WTERMSIG(status), SIGTERM);
}

// --- bounds: resolutions, counts and magnitudes refused at load -------------------------

// Exit 2 and a message holding every one of `parts`.
void expect_refused(const Result& r, const std::vector<std::string>& parts) {
  EXPECT_EQ(r.rc, 2) << r.err;
  for (const std::string& p : parts) EXPECT_NE(r.err.find(p), std::string::npos) << "no \"" << p << "\" in: " << r.err;
  EXPECT_LE(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
}

TEST_F(Tool, SceneMagnitudesAreRefusedAtLoadWithTheReason) {
  const auto run = [&](const std::string& set) {
    return granular("run '" + kChute + "' -n 10 -q --scene-set '" + set + "'");
  };
  expect_refused(run("domain.gravity=[0,-1e308]"), {"domain.gravity = [0, -1e308]", "2 |g| height", "<= 1e100"});
  expect_refused(run("init.temperature=1e308"), {"init.temperature = 1e308", "<= 1e100"});
  expect_refused(run("domain.height=1e308"), {"domain.height = 1e308", "cell grid", "at most 2e9 cells"});
  expect_refused(run("domain.width=1e12"), {"domain.width = 1e12", "at most 2e9 cells"});
  expect_refused(run("injection.velocity=[0,-1e60]"), {"injection.velocity", "<= 1e100"});
  // The diameter redraw loop would (almost) never accept a draw.
  expect_refused(run("grains.delta_cut=1e-300"), {"grains.delta_cut = 1e-300", "must be >= 0.0013", "redraw"});
  // Moderate values still run.
  EXPECT_EQ(run("domain.gravity=[0,-1e10]").rc, 0);
  EXPECT_EQ(run("grains.delta_cut=0.01").rc, 0);
}

TEST_F(Tool, FilesThatCannotEndAreRefused) {
  // A scene or an initial state that is not a regular file (reading it would never end).
  expect_refused(granular("run /dev/zero -q"), {"/dev/zero: cannot open scene file (not a regular file)"});
  const auto scene = [&](const std::string& name, int count, const std::string& file) {
    put(path(name), "[domain]\nkind = \"box\"\nwidth = 40.0\nheight = 40.0\ngravity = [0.0, 0.0]\n[grains]\ncount = " +
                        std::to_string(count) + "\n[init]\nkind = \"file\"\nfile = \"" + file + "\"\n");
    return path(name).string();
  };
  expect_refused(granular("run '" + scene("zero.toml", 1, "/dev/zero") + "' -n 1 -q"),
                 {"/dev/zero: cannot open initial state file", "not a regular file"});
  // Larger than 256 bytes per grain + 1 MiB.
  put(path("big.txt"), std::string(2u << 20, '#'));
  expect_refused(granular("run '" + scene("big.toml", 2, "big.txt") + "' -n 1 -q"),
                 {"big.txt: cannot open initial state file", "more than the limit of 1049088", "256 bytes per grain"});
  // More grain lines than grains.count: refused at the first one too many.
  put(path("three.txt"), "0 10 0 0 2\n5 10 0 0 2\n10 10 0 0 2\n");
  expect_refused(granular("run '" + scene("two.toml", 2, "three.txt") + "' -n 1 -q"),
                 {"three.txt:3: more grains than grains.count = 2"});
}

TEST_F(Tool, TimeResolutionsAreBoundedByWhatTheRunCanHold) {
  const std::string out = path("r.h5").string();
  // Shorter than 1e-6 of a diameter-crossing time: refused whatever the run's length.
  expect_refused(granular("run '" + kBox + "' -n 1000 -q -e stress --set window=1e-300 --out '" + out + "'"),
                 {"--set window=1e-300 (stress)", "cross its diameter", "must be >= "});
  expect_refused(granular("run '" + kBox + "' -n 1000 -q --sample-interval 1e-300"),
                 {"--sample-interval 1e-300", "cross its diameter"});
  // A known length: the windows' sums must fit the 2 GiB budget, the samples 1e8.
  expect_refused(granular("run '" + kBox + "' --time 1e6 -q -e stress --set window=1e-3 --out '" + out + "'"),
                 {"--set window=0.001 (stress)", "1e+09 windows", "memory budget of 2 GiB", "use window >= "});
  expect_refused(granular("run '" + kBox + "' --time 1e6 -q --sample-interval 1e-3"),
                 {"--sample-interval 0.001", "1e+09 samples", "at most 1e+08"});
  // One window's sums over half the budget: the cells are refused.
  expect_refused(granular("run '" + kBox + "' -n 1000 -q -e stress --set cells=5000,10000 --out '" + out + "'"),
                 {"--set cells=5000,10000 (stress)", "GiB", "use fewer cells"});
  // Counts of cells and bins have fixed caps, named in the refusal.
  expect_refused(granular("run '" + kBox + "' -n 10 -q -e stress --set cells=10000,10000 --out '" + out + "'"),
                 {"stress: cells = 10000,10000: more than 5e7 cells"});
  expect_refused(granular("run '" + kBox + "' -n 10 -q -e free-times --set bins_per_decade=20000 --out '" + out + "'"),
                 {"bins_per_decade", "[1, 10000]"});
  EXPECT_FALSE(fs::exists(out));
  // The stream's time span bounds estimate and replay the same way.
  const std::string stream = path("s.h5").string();
  ASSERT_EQ(granular("run '" + kBox + "' --time 2 -q --record '" + stream + "'").rc, 0);
  expect_refused(granular("estimate '" + stream + "' -e stress --set window=1e-300 --out '" + out + "'"),
                 {"--set window=1e-300 (stress)", "cross its diameter"});
  expect_refused(granular("replay '" + stream + "' --sample-interval 1e-300"), {"--sample-interval 1e-300"});
  EXPECT_EQ(granular("replay '" + stream + "' --sample-interval 0.01 -q").rc, 0);
}

// --- numbers parsed strictly -------------------------------------------------------------

TEST_F(Tool, SeedsAndTimesAreParsedStrictly) {
  for (const std::string seed : {"-1", "18446744073709551616", "18446744073709551615", "9223372036854775808",
                                 "99999999999999999999999", "1.5", "0x10", "1e3"}) {
    expect_refused(granular("run '" + kBox + "' -n 10 -q --seed " + seed),
                   {"--seed: must be an integer in [0, 9223372036854775807] (as scene.seed), not " + seed});
  }
  const Result ok =
      granular("run '" + kBox + "' -n 10 -q --seed 9223372036854775807 --summary '" + path("s.json").string() + "'");
  ASSERT_EQ(ok.rc, 0) << ok.err;
  EXPECT_EQ(nlohmann::json::parse(slurp(path("s.json")))["seed"].get<std::uint64_t>(), 9223372036854775807ull);
  expect_refused(granular("fit x.h5 --seed -1"), {"--seed: must be an integer"});
  // A short message, not the largest double printed in full.
  for (const std::string t : {"inf", "1e400", "nan", "-1", "0"}) {
    const Result r = granular("run '" + kBox + "' -q --time " + t);
    expect_refused(r, {"--time: must be a finite number > 0, not " + t});
    EXPECT_LT(r.err.size(), 200u) << r.err;
  }
  expect_refused(granular("run '" + kBox + "' -q -n 10 --sample-interval inf"),
                 {"--sample-interval: must be a finite number >= 0, not inf"});
  // Counts out of range are refused, never saturated.
  expect_refused(granular("run '" + kBox + "' -q -n 1e20"), {"--collisions", "1e20"});
}

TEST_F(Tool, ReversedReplayRangesAreRefused) {
  const std::string stream = path("s.h5").string();
  ASSERT_EQ(granular("run '" + kBox + "' -n 2000 -q --record '" + stream + "'").rc, 0);
  expect_refused(granular("replay '" + stream + "' --from-event 100 --to-event 50"),
                 {"--from-event 100 must be before --to-event 50"});
  expect_refused(granular("replay '" + stream + "' --from-event 50 --to-event 50"), {"selects no event"});
  expect_refused(granular("replay '" + stream + "' --from-time 2 --to-time 1"),
                 {"--from-time 2 must be before --to-time 1"});
  expect_refused(granular("estimate '" + stream + "' -e stress --from-event 100 --to-event 50 --out '" +
                          path("r.h5").string() + "'"),
                 {"--from-event 100 must be before --to-event 50"});
  EXPECT_EQ(granular("replay '" + stream + "' --from-event 50 --to-event 100 -q").rc, 0);
}

// --- init.temperature ----------------------------------------------------------------------

// The initial velocities have variance init.temperature per component whatever
// the mass: the granular temperature per unit mass T = (<vx^2> + <vy^2>) / 2
// that the estimators measure (docs/scenes.md, docs/estimators.md).
TEST(InitTemperature, IsTheVelocityVariancePerComponentWhateverTheMass) {
  const double T = 2.5;
  const granular::Scene scene = granular::parse_scene(
      "[domain]\nkind = \"periodic\"\nwidth = 200.0\nheight = 200.0\ngravity = [0.0, 0.0]\n"
      "[grains]\ncount = 2000\nmass = 4.0\n[init]\nkind = \"lattice\"\ntemperature = 2.5\n",
      "<memory>");
  const granular::Engine engine(scene);
  const granular::Snapshot snap = engine.snapshot();
  double s2 = 0.0;
  for (const granular::Vec2& v : snap.v) s2 += v.x * v.x + v.y * v.y;
  const double n = 2.0 * static_cast<double>(snap.v.size());  // velocity components
  const double variance = s2 / n;
  // The mean is removed from the draws: E[variance] = T (N - 1) / N. The
  // standard error of a variance of n normal values is T sqrt(2 / n) (1.6%
  // here); 5 of them. T / mass (the old draw) would give 0.625.
  const double expected = T * (static_cast<double>(snap.v.size()) - 1.0) / static_cast<double>(snap.v.size());
  EXPECT_NEAR(variance, expected, 5.0 * T * std::sqrt(2.0 / n));
}

}  // namespace
