// The `granular` command end to end: runs the built binary and checks exit
// codes, messages, the JSON summary and the bench output (docs/cli.md).
#include "cli_test_util.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "granular/version.hpp"

namespace {

using granular::test::kTool;
using granular::test::Result;
using granular::test::slurp;

namespace fs = std::filesystem;

const std::string kChute = GRANULAR_SOURCE_DIR "/data/scenes/chute-w50-mu0.9-p0.5.toml";

std::vector<std::string> lines(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) out.push_back(line);
  return out;
}

class Cli : public granular::test::CliTest {
 protected:
  Cli() : CliTest("granular-cli-test") {}

  nlohmann::json summary(const std::string& name) const { return nlohmann::json::parse(slurp(path(name))); }
};

TEST_F(Cli, HelpOfEveryCommandExitsZero) {
  for (const std::string args : {"--help", "run --help", "bench --help"}) {
    const Result r = granular(args);
    EXPECT_EQ(r.rc, 0) << args << "\n" << r.err;
    EXPECT_NE(r.out.find("Usage"), std::string::npos) << args;
  }
}

TEST_F(Cli, VersionPrintsTheLibraryVersion) {
  const Result r = granular("--version");
  EXPECT_EQ(r.rc, 0);
  EXPECT_NE(r.out.find(granular::kVersion), std::string::npos) << r.out;
}

TEST_F(Cli, BadCommandLineExitsTwoWithOneLine) {
  for (const std::string& args :
       std::vector<std::string>{"", "nosuchcommand", "run " + kChute + " --bogus", "run " + kChute + " --collisions -5",
                                "run " + kChute + " --collisions 1.5", "run " + kChute + " --time -1",
                                "run --seed 3 --resume " + kChute, "run", "bench --case no-such-case"}) {
    const Result r = granular(args);
    EXPECT_EQ(r.rc, 2) << args << "\n" << r.err;
    EXPECT_EQ(lines(r.err).size(), 1u) << args << "\n" << r.err;
    EXPECT_EQ(r.err.rfind("granular", 0), 0u) << r.err;
  }
}

TEST_F(Cli, MissingSceneFileIsNamedInOneLine) {
  const std::string missing = path("no-such-scene.toml");
  const Result r = granular("run '" + missing + "' --collisions 10");
  EXPECT_NE(r.rc, 0);
  ASSERT_EQ(lines(r.err).size(), 1u) << r.err;
  EXPECT_EQ(r.err.rfind("granular run: ", 0), 0u) << r.err;
  EXPECT_NE(r.err.find("no-such-scene.toml"), std::string::npos) << r.err;
}

TEST_F(Cli, BadSceneExitsTwoNamingTheKey) {
  std::ofstream(path("bad.toml")) << "[domain]\nkind = \"chute\"\nwidth = -3\n";
  const Result r = granular("run '" + path("bad.toml") + "' --collisions 10");
  EXPECT_EQ(r.rc, 2) << r.err;
  ASSERT_EQ(lines(r.err).size(), 1u) << r.err;
  EXPECT_EQ(r.err.rfind("granular run: ", 0), 0u) << r.err;
  EXPECT_NE(r.err.find("domain.width"), std::string::npos) << r.err;
}

TEST_F(Cli, RunWritesEveryRequiredSummaryKey) {
  const Result r = granular("run " + kChute + " --collisions 20000 --transient 0 --summary '" + path("S.json") + "'");
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_EQ(r.err, "");  // stderr is not a terminal: no progress line
  EXPECT_NE(r.out.find("collisions:"), std::string::npos) << r.out;
  const nlohmann::json j = summary("S.json");
  for (const char* key :
       {"collisions", "events", "simulated_time", "cpu_seconds", "wall_seconds", "collisions_per_cpu_second", "grains",
        "packing_fraction", "energy_dissipated", "seed", "transient_collisions", "sieve_reflections", "sieve_escapes",
        "wall_collisions", "kinetic_energy", "mean_vy"}) {
    ASSERT_TRUE(j.contains(key)) << key;
    ASSERT_TRUE(j[key].is_number()) << key << " = " << j[key];
    EXPECT_TRUE(std::isfinite(j[key].get<double>())) << key << " = " << j[key];
  }
  for (const char* key : {"scene", "stop_reason", "version"}) {
    ASSERT_TRUE(j.contains(key)) << key;
    EXPECT_TRUE(j[key].is_string()) << key;
  }
  EXPECT_EQ(j["collisions"].get<std::uint64_t>(), 20000u);
  EXPECT_EQ(j["transient_collisions"].get<std::uint64_t>(), 0u);
  EXPECT_EQ(j["stop_reason"], "collisions");
  EXPECT_EQ(j["version"], granular::kVersion);
  EXPECT_GE(j["events"].get<std::uint64_t>(), 20000u);
  EXPECT_GT(j["simulated_time"].get<double>(), 0.0);
  EXPECT_GT(j["energy_dissipated"].get<double>(), 0.0);  // mu = 0.9
  EXPECT_GT(j["packing_fraction"].get<double>(), 0.0);
  EXPECT_LT(j["packing_fraction"].get<double>(), 0.91);  // below close packing of disks
}

TEST_F(Cli, TransientIsCountedSeparately) {
  const Result r = granular("run " + kChute + " --transient 5000 --collisions 7000 --summary '" + path("S.json") + "'");
  ASSERT_EQ(r.rc, 0) << r.err;
  const nlohmann::json j = summary("S.json");
  EXPECT_EQ(j["transient_collisions"].get<std::uint64_t>(), 5000u);
  EXPECT_EQ(j["collisions"].get<std::uint64_t>(), 7000u);
  EXPECT_GT(j["time_start"].get<double>(), 0.0);
}

TEST_F(Cli, TimeLimitStopsAtThatTime) {
  const Result r = granular("run " + kChute + " --time 0.5 --quiet --summary '" + path("S.json") + "'");
  ASSERT_EQ(r.rc, 0) << r.err;
  const nlohmann::json j = summary("S.json");
  EXPECT_EQ(j["stop_reason"], "time");
  EXPECT_NEAR(j["simulated_time"].get<double>(), 0.5, 1e-9);
}

TEST_F(Cli, SeedOptionOverridesTheScene) {
  const std::string s1 = path("s1.json"), s2 = path("s2.json");
  ASSERT_EQ(granular("run " + kChute + " --collisions 2000 --seed 7 --summary '" + s1 + "'").rc, 0);
  ASSERT_EQ(granular("run " + kChute + " --collisions 2000 --seed 8 --summary '" + s2 + "'").rc, 0);
  const nlohmann::json a = summary("s1.json"), b = summary("s2.json");
  EXPECT_EQ(a["seed"].get<std::uint64_t>(), 7u);
  EXPECT_EQ(b["seed"].get<std::uint64_t>(), 8u);
  EXPECT_NE(a["state_hash"], b["state_hash"]);
}

// Checkpoint after 6000 collisions and resume for 4000 more: the same state as
// 10000 collisions in one go (the engine promises a bit-identical restart).
TEST_F(Cli, ResumeContinuesExactly) {
  const std::string ckpt = path("c.h5");
  ASSERT_EQ(granular("run " + kChute + " --collisions 10000 --summary '" + path("whole.json") + "'").rc, 0);
  ASSERT_EQ(granular("run " + kChute + " --collisions 6000 --checkpoint '" + ckpt + "'").rc, 0);
  ASSERT_TRUE(fs::exists(ckpt));
  const Result r = granular("run --resume '" + ckpt + "' --collisions 4000 --summary '" + path("resumed.json") + "'");
  ASSERT_EQ(r.rc, 0) << r.err;
  const nlohmann::json whole = summary("whole.json"), resumed = summary("resumed.json");
  EXPECT_EQ(resumed["collisions"].get<std::uint64_t>(), 4000u);
  EXPECT_EQ(resumed["state_hash"], whole["state_hash"]);
  EXPECT_EQ(resumed["time_end"].get<double>(), whole["time_end"].get<double>());
}

TEST_F(Cli, ResumeRefusesADifferentScene) {
  const std::string ckpt = path("c.h5");
  ASSERT_EQ(granular("run " + kChute + " --collisions 1000 --checkpoint '" + ckpt + "'").rc, 0);
  const std::string other = GRANULAR_SOURCE_DIR "/data/scenes/box-inelastic.toml";
  const Result r = granular("run " + other + " --resume '" + ckpt + "' --collisions 1000");
  EXPECT_EQ(r.rc, 2) << r.err;
  EXPECT_NE(r.err.find("differs"), std::string::npos) << r.err;
  EXPECT_EQ(granular("run " + kChute + " --resume '" + ckpt + "' --collisions 1000").rc, 0);
}

// Strongly inelastic grains settling in a box with no collapse model and a
// hair-trigger detector: the run must stop, say why, and still write the summary.
TEST_F(Cli, CollapseExitsThreeAndStillWritesTheSummary) {
  std::ofstream(path("collapse.toml")) << "[domain]\nkind = \"box\"\nwidth = 30.0\nheight = 60.0\n"
                                          "[grains]\ncount = 150\neps_d = 0.0\n"
                                          "[collisions]\nmu = 0.5\nmu_wall = 0.5\ncollapse_model = \"none\"\n"
                                          "collapse_count = 20\ncollapse_dt = 1e-2\n";
  const Result r = granular("run '" + path("collapse.toml") + "' --collisions 1e6 --summary '" + path("S.json") + "'");
  EXPECT_EQ(r.rc, 3) << r.err;
  EXPECT_NE(r.err.find("collapse"), std::string::npos) << r.err;
  const nlohmann::json j = summary("S.json");
  EXPECT_EQ(j["stop_reason"], "collapse");
  EXPECT_LT(j["collisions"].get<std::uint64_t>(), 1000000u);
  EXPECT_TRUE(j["collapse_message"].is_string());
}

TEST_F(Cli, BenchPrintsOneJsonLinePerCase) {
  const Result r = granular("bench --quick --json --case periodic-eta0.72-n1000 --min-time 0.2");
  ASSERT_EQ(r.rc, 0) << r.err;
  const std::vector<std::string> out = lines(r.out);
  ASSERT_EQ(out.size(), 1u) << r.out;
  const nlohmann::json j = nlohmann::json::parse(out[0]);
  EXPECT_EQ(j["case"], "periodic-eta0.72-n1000");
  EXPECT_EQ(j["grains"].get<int>(), 1000);
  EXPECT_NEAR(j["packing_fraction"].get<double>(), 0.72, 1e-9);
  EXPECT_GT(j["collisions_per_cpu_second"].get<double>(), 0.0);
  EXPECT_GE(j["cpu_seconds"].get<double>(), 0.2);
  EXPECT_GT(j["collisions"].get<std::uint64_t>(), 0u);
  EXPECT_GT(j["events_per_cpu_second"].get<double>(), j["collisions_per_cpu_second"].get<double>());
}

// --compare FILE: a saved --json run gives each case the ratio of its rate
// to the saved one. The saved file is edited to a known rate, so the ratio
// must be this run's own rate over it; a file that is not bench output is
// refused naming its line.
TEST_F(Cli, BenchComparesWithASavedRun) {
  std::ofstream(path("saved.jsonl"))
      << "{\"case\": \"periodic-eta0.72-n1000\", \"grains\": 1000, "
         "\"collisions_per_cpu_second\": 1000.0, \"simulated_time_per_cpu_second\": 2.0}\n";
  const Result r =
      granular("bench --json --case periodic-eta0.72-n1000 --min-time 0.2 --compare '" + path("saved.jsonl") + "'");
  ASSERT_EQ(r.rc, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(lines(r.out).at(0));
  EXPECT_DOUBLE_EQ(j["compare_ratio"].get<double>(), j["collisions_per_cpu_second"].get<double>() / 1000.0);
  EXPECT_DOUBLE_EQ(j["compare_time_ratio"].get<double>(), j["simulated_time_per_cpu_second"].get<double>() / 2.0);
  std::ofstream(path("bad.jsonl")) << "{\"case\": \"x\", \"collisions_per_cpu_second\": 1}\nnot json\n";
  const Result bad = granular("bench --case periodic-eta0.72-n1000 --compare '" + path("bad.jsonl") + "'");
  EXPECT_EQ(bad.rc, 2);
  EXPECT_NE(bad.err.find("bad.jsonl:2: not a JSON object"), std::string::npos) << bad.err;
}

// The shipped peer reference (bench/peer-skoge-donev-2d.jsonl) reads as a
// saved run: each gas case's ratio is this run's rate over the peer's, whose
// figure is the table (Skoge/Donev code in 2-D: 0.916 M collisions per
// CPU second at N = 1e3, φ = 0.72), and the file holds all eight cases.
TEST_F(Cli, BenchComparesWithTheShippedPeerReference) {
  const std::string peer = std::string(GRANULAR_SOURCE_DIR) + "/bench/peer-skoge-donev-2d.jsonl";
  const Result r = granular("bench --json --case periodic-eta0.72-n1000 --min-time 0.1 --compare '" + peer + "'");
  ASSERT_EQ(r.rc, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(lines(r.out).at(0));
  EXPECT_DOUBLE_EQ(j["compare_ratio"].get<double>(), j["collisions_per_cpu_second"].get<double>() / 0.916e6);
  std::ifstream in(peer);
  std::string line;
  int cases = 0;
  while (std::getline(in, line)) cases += nlohmann::json::parse(line).contains("peer") ? 1 : 0;
  EXPECT_EQ(cases, 8);
}

// The collapse model's accounting in the summary: with tc = 1e-3 on the
// W = 50 chute the TC model makes far more than 5% of the collisions elastic
// (docs/tradeoffs.md), so the default --guard-warn 0.05 warns, naming the key.
TEST_F(Cli, RunReportsWhatTheCollapseModelChanged) {
  const Result r =
      granular("run " + kChute + " --scene-set collisions.collapse_model=tc --scene-set collisions.tc=1e-3 " +
               "--transient 2e5 --collisions 2e5 -q --summary '" + path("S.json") + "'");
  ASSERT_EQ(r.rc, 0) << r.err;
  const nlohmann::json j = summary("S.json");
  EXPECT_EQ(j["collapse_model"], "tc");
  const double f = j["elastic_by_model_fraction"].get<double>();
  EXPECT_GT(f, 0.05);
  EXPECT_LT(f, 1.0);
  // The fraction is the count over the collisions (to the rounding of one division).
  const double n = static_cast<double>(j["collisions"].get<std::uint64_t>());
  EXPECT_NEAR(static_cast<double>(j["elastic_by_model"].get<std::uint64_t>()), f * n, 1e-12 * n);
  // The mean restitution of f elastic collisions and 1 - f at mu = 0.9.
  EXPECT_NEAR(j["effective_mu"].get<double>(), 0.9 * (1 - f) + f, 1e-15);
  const double kept = j["energy_kept_by_model_fraction"].get<double>();
  EXPECT_GT(kept, 0.0);
  EXPECT_LT(kept, 1.0);
  EXPECT_NEAR(j["simulated_time_per_cpu_second"].get<double>(),
              j["simulated_time"].get<double>() / j["cpu_seconds"].get<double>(), 1e-9);
  ASSERT_EQ(j["warnings"].size(), 1u);
  EXPECT_NE(r.err.find("warning"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("collisions.tc = 0.001"), std::string::npos) << r.err;
  EXPECT_NE(r.out.find("collapse model"), std::string::npos) << r.out;
  EXPECT_EQ(j["scene_set"].size(), 2u);
  // Above the threshold only: --guard-warn 1 never warns.
  const Result quiet =
      granular("run " + kChute + " --scene-set collisions.collapse_model=tc --scene-set collisions.tc=1e-3 " +
               "--collisions 2e4 -q --guard-warn 1 --summary '" + path("Q.json") + "'");
  ASSERT_EQ(quiet.rc, 0) << quiet.err;
  EXPECT_EQ(summary("Q.json")["warnings"].size(), 0u);
  EXPECT_EQ(quiet.err.find("warning"), std::string::npos) << quiet.err;
}

TEST_F(Cli, SceneSetIsValidatedLikeTheFile) {
  Result r = granular("run " + kChute + " --collisions 10 --scene-set collisions.mu=2");
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("collisions.mu = 2"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("set on the command line: collisions.mu=2"), std::string::npos) << r.err;
  r = granular("run " + kChute + " --collisions 10 --scene-set nosuch.key=1");
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("unknown table nosuch"), std::string::npos) << r.err;
  r = granular("run " + kChute + " --collisions 10 --scene-set collisions.nosuch=1");
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("unknown key collisions.nosuch"), std::string::npos) << r.err;
  r = granular("run " + kChute + " --collisions 10 --scene-set mu");
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("TABLE.KEY=VALUE"), std::string::npos) << r.err;
  // A valid one changes the scene: grains.count = 1000 gives 1000 grains.
  r = granular("run " + kChute + " --collisions 1000 -q --scene-set grains.count=1000 --summary '" + path("S.json") +
               "'");
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_EQ(summary("S.json")["grains"].get<int>(), 1000);
}

TEST_F(Cli, TradeoffWritesJsonTableAndFigure) {
  const Result bad = granular("tradeoff " + kChute + " --knob nosuch=1,2 --out '" + path("T") + "'");
  EXPECT_EQ(bad.rc, 2);
  EXPECT_NE(bad.err.find("unknown knob"), std::string::npos) << bad.err;
  const Result badvalue = granular("tradeoff " + kChute + " --knob collisions.mu=0.9,2 --out '" + path("T") + "'");
  EXPECT_EQ(badvalue.rc, 2);
  EXPECT_NE(badvalue.err.find("collisions.mu = 2"), std::string::npos) << badvalue.err;
  // A chute of 1200 grains: its column (about 110 high) stays clear of the
  // injection band after a short transient, so no run can fail to inject.
  std::string text = slurp(kChute);
  const std::size_t at = text.find("count = 3100");
  ASSERT_NE(at, std::string::npos);
  text.replace(at, 12, "count = 1200");
  std::ofstream(path("small.toml")) << text;
  const Result r = granular("tradeoff '" + path("small.toml") +
                            "' --knob tc=0,1e-3 --time 1 --at 40 --transient 3e5 --out '" + path("T") + "'");
  ASSERT_EQ(r.rc, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(slurp(fs::path(path("T")) / "tradeoff.json"));
  ASSERT_EQ(j["rows"].size(), 2u);
  const nlohmann::json& ref = j["rows"][0];
  const nlohmann::json& tc = j["rows"][1];
  EXPECT_EQ(ref["value"], "0");
  EXPECT_TRUE(ref["reference"].get<bool>());
  EXPECT_EQ(ref["elastic_by_model_fraction"].get<double>(), 0.0);  // no model: nothing changed
  EXPECT_GT(tc["elastic_by_model_fraction"].get<double>(), 0.05);
  for (const char* name :
       {"packing_fraction", "vy_centre", "vy_wall", "temperature_centre", "sigma_yy_centre", "dissipation_rate"}) {
    ASSERT_TRUE(tc["observables"].contains(name)) << name;
    EXPECT_EQ(ref["observables"][name]["deviation_sigma"].get<double>(), 0.0) << name;
    EXPECT_TRUE(tc["observables"][name]["value"].is_number()) << name;
  }
  for (const nlohmann::json& row : j["rows"]) {
    EXPECT_GT(row["simulated_time_per_cpu_second"].get<double>(), 0.0);
    EXPECT_GT(row["engine_simulated_time_per_cpu_second"].get<double>(), 0.0);
    EXPECT_NEAR(row["simulated_time"].get<double>(), 1.0, 1e-9);
  }
  EXPECT_TRUE(fs::exists(fs::path(path("T")) / "tradeoff.md"));
  EXPECT_GT(fs::file_size(fs::path(path("T")) / "tradeoff.png"), 1000u);
  EXPECT_TRUE(fs::exists(fs::path(path("T")) / "steady.h5"));
}

}  // namespace

namespace {

// The limits of granular run and the runs that cannot progress (docs/cli.md).
TEST_F(Cli, RunOneGrainWithCollisionsIsRefused) {
  const Result r =
      granular("run '" + kChute + "' --scene-set grains.count=1 --scene-set sieve.p=1 --collisions 1e6 -q");
  EXPECT_EQ(r.rc, 2) << r.err;
  EXPECT_NE(r.err.find("fewer than 2 grains"), std::string::npos) << r.err;
  // With a time limit it runs (and ends).
  const Result t = granular("run '" + kChute + "' --scene-set grains.count=1 --scene-set sieve.p=1 --time 5 -q");
  EXPECT_EQ(t.rc, 0) << t.err;
  EXPECT_NE(t.out.find("stop reason:                time"), std::string::npos) << t.out;
}

TEST_F(Cli, RunEventsAndCpuTimeLimits) {
  const Result e = granular("run '" + kChute + "' --events 5000 -q --summary '" + path("e.json") + "'");
  ASSERT_EQ(e.rc, 0) << e.err;
  const auto je = summary("e.json");
  EXPECT_EQ(je["stop_reason"], "events");
  EXPECT_EQ(je["events"], 5000);
  const Result c =
      granular("run '" + kChute + "' --collisions 1e12 --cpu-time 0.5 -q --summary '" + path("c.json") + "'");
  ASSERT_EQ(c.rc, 0) << c.err;
  const auto jc = summary("c.json");
  EXPECT_EQ(jc["stop_reason"], "cpu_time");
  EXPECT_GE(jc["cpu_seconds"].get<double>(), 0.5);
  EXPECT_LT(jc["cpu_seconds"].get<double>(), 3.0);
  EXPECT_EQ(jc["injection_waits"], 0);
}

}  // namespace

namespace {

// Progress in a log (docs/cli.md "Progress"): with stderr redirected to a
// file, one whole line per --progress-every interval, with what is done, the
// rate and an ETA; none with 0, and none from a run shorter than the default
// 30 s interval. A short run with a tiny interval, so the test takes ~1 s.
TEST_F(Cli, ProgressLinesInALog) {
  const std::string stream = path("s.h5");
  const Result r = granular("run '" + kChute + "' --collisions 2e5 --progress-every 0.02 --record '" + stream + "'");
  ASSERT_EQ(r.rc, 0) << r.err;
  bool found = false;
  for (const std::string& l : lines(r.err)) {
    if (l.rfind("granular run: run: ", 0) != 0) continue;
    found = true;
    EXPECT_EQ(l.find('\r'), std::string::npos) << l;  // whole lines, never rewritten in place
    EXPECT_NE(l.find("/ 200.0k collisions ("), std::string::npos) << l;
    EXPECT_NE(l.find("/s, "), std::string::npos) << l;
    EXPECT_NE(l.find(", ETA "), std::string::npos) << l;
  }
  EXPECT_TRUE(found) << r.err;
  // The offline tools report through the same helper.
  const Result e = granular("estimate '" + stream +
                            "' --estimators energy --set window=1 --progress-every 0.02 --out '" + path("r.h5") + "'");
  ASSERT_EQ(e.rc, 0) << e.err;
  EXPECT_NE(e.err.find("granular estimate: replay: "), std::string::npos) << e.err;
  EXPECT_NE(e.err.find(" events ("), std::string::npos) << e.err;
  // 0: none; the default interval (30 s): none from a short run.
  for (const std::string opt : {" --progress-every 0", ""}) {
    const Result q = granular("run '" + kChute + "' --collisions 2e5" + opt);
    ASSERT_EQ(q.rc, 0) << q.err;
    EXPECT_EQ(q.err.find("granular run: run: "), std::string::npos) << opt << ": " << q.err;
  }
  // A bad interval is refused like any other option value.
  const Result bad = granular("run '" + kChute + "' --collisions 10 --progress-every -1");
  EXPECT_EQ(bad.rc, 2) << bad.err;
  EXPECT_NE(bad.err.find("--progress-every"), std::string::npos) << bad.err;
}

// The stream's default profile is the minimal one, and a recording estimated
// above 4 GB is warned about before it starts (docs/cli.md "Stream size"):
// 1e8 collisions x 155 bytes (the full columns) = 15.5 GB; the minimal
// profile's 18 bytes x 1e8 = 1.8 GB stays below. --cpu-time keeps the runs short.
TEST_F(Cli, RecordDefaultsToMinimalAndWarnsBeforeALargeFullStream) {
  const Result full = granular("run '" + kChute + "' --collisions 1e8 --cpu-time 0.2 -q --profile full --record '" +
                               path("f.h5") + "' --summary '" + path("f.json") + "'");
  ASSERT_EQ(full.rc, 0) << full.err;
  EXPECT_NE(full.err.find("warning: --record " + path("f.h5") +
                          ": the stream will take about 15.5 GB (1e+08 "
                          "events"),
            std::string::npos)
      << full.err;
  EXPECT_NE(full.err.find("the minimal profile (exact replay by re-simulation) would take about 1.8 GB"),
            std::string::npos)
      << full.err;
  const nlohmann::json fj = summary("f.json");
  bool in_summary = false;
  for (const auto& w : fj["warnings"])
    in_summary = in_summary || w.get<std::string>().find("15.5 GB") != std::string::npos;
  EXPECT_TRUE(in_summary);
  const Result minimal = granular("run '" + kChute + "' --collisions 1e8 --cpu-time 0.2 -q --record '" + path("m.h5") +
                                  "' --summary '" + path("m.json") + "'");
  ASSERT_EQ(minimal.rc, 0) << minimal.err;
  EXPECT_EQ(minimal.err.find("--record"), std::string::npos) << minimal.err;
  EXPECT_EQ(summary("m.json")["record_columns"].size(), 5u);  // time, kind, i, j, outcome
}

}  // namespace
