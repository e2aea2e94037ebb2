// init.kind = "compress": Lubachevsky–Stillinger growth to a dense state
// (docs/physics.md "Dense initial states"). Dense states reached and then
// run with no overlap and exact energy; jamming densities against the
// literature; box and chute; the keys refused at load; `granular run`'s
// summary keys.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "granular/granular.hpp"

namespace {

using namespace granular;
namespace fs = std::filesystem;

// The side of a square domain that N grains of mean area pi (1 + eps^2/4) fill to eta.
double side(int n, double eps_d, double eta) {
  return std::sqrt(n * std::numbers::pi * (1.0 + eps_d * eps_d / 4.0) / eta);
}

std::string periodic_toml(int n, double eps_d, double eta, const std::string& extra_init = "") {
  std::ostringstream os;
  os.precision(17);
  const double l = side(n, eps_d, eta);
  os << "[domain]\nkind = \"periodic\"\nwidth = " << l << "\nheight = " << l << "\ngravity = [0.0, 0.0]\n"
     << "[grains]\ncount = " << n << "\neps_d = " << eps_d << "\n"
     << "[collisions]\nmu = 1.0\n"
     << "[init]\nkind = \"compress\"\npacking_fraction = " << eta << "\n"
     << extra_init;
  return os.str();
}

// Smallest gap |r_ij| - (r_i + r_j) over all pairs, in units of the pair's
// contact distance (minimum image in a periodic domain). O(N^2): independent
// of the engine's and the growth's cell lists.
double min_relative_gap(const Snapshot& s, const Scene& scene) {
  double worst = std::numeric_limits<double>::infinity();
  const bool per = scene.domain == DomainKind::kPeriodic;
  for (std::size_t i = 0; i < s.r.size(); ++i) {
    for (std::size_t j = i + 1; j < s.r.size(); ++j) {
      double dx = s.r[j].x - s.r[i].x, dy = s.r[j].y - s.r[i].y;
      if (per) {
        dx -= scene.width * std::round(dx / scene.width);
        dy -= scene.height * std::round(dy / scene.height);
      }
      const double sg = s.radius[i] + s.radius[j];
      worst = std::min(worst, (std::sqrt(dx * dx + dy * dy) - sg) / sg);
    }
  }
  return worst;
}

double area_of(const Snapshot& s) {
  double a = 0;
  for (double r : s.radius) a += std::numbers::pi * r * r;
  return a;
}

// Checks every pair collision's contact distance against the radii.
struct ContactCheck : Observer {
  std::vector<double> radius;
  double worst = 0;  // largest (sum of radii - distance) / sum of radii
  std::uint64_t pairs = 0;
  std::uint32_t wants() const override { return kPairEvents; }
  void on_attach(const Scene&, const Sample& s) override { radius.assign(s.radius.begin(), s.radius.end()); }
  void on_pair(const PairCollision& e) override {
    const double sg = radius[e.i] + radius[e.j];
    worst = std::max(worst, (sg - e.distance) / sg);
    ++pairs;
  }
};

// A polydisperse gas (the paper's eps_d = 0.1) grown to eta = 0.85, then run
// elastically for 20 collisions per grain.
TEST(Compress, PolydisperseGasAt085RunsWithoutOverlapAndConservesEnergy) {
  const int n = 1000;
  const Scene scene = parse_scene(periodic_toml(n, 0.1, 0.85), "dense.toml");
  Engine engine(scene);  // its start() runs check_overlaps: an overlap would throw here
  const CompressReport* rep = engine.compress_report();
  ASSERT_NE(rep, nullptr);
  EXPECT_EQ(rep->outcome, CompressOutcome::kReached);
  const Snapshot s0 = engine.snapshot();
  // The reported fraction is the area of the grains the engine holds.
  const double eta = area_of(s0) / (scene.width * scene.height);
  EXPECT_NEAR(rep->packing_fraction, eta, 1e-12);
  // The drawn diameters fill 0.85 on average; their area scatters by
  // eps_d / sqrt(N) relatively (var(r^2) = eps_d^2 for r = 1 + eps_d delta / 2).
  EXPECT_NEAR(eta, 0.85, 4 * 0.85 * 0.1 / std::sqrt(static_cast<double>(n)));
  EXPECT_GT(rep->reduced_pressure, 1.0);
  EXPECT_TRUE(std::isfinite(rep->reduced_pressure_err));
  EXPECT_GE(min_relative_gap(s0, scene), -1e-12);
  // Velocities redrawn at init.temperature = 1: zero momentum, kT = KE / N = 1
  // within 4 standard errors (KE / N has relative sd 1 / sqrt(N) in 2-D).
  const Vec2 p = engine.momentum();
  EXPECT_LT(std::hypot(p.x, p.y), 1e-10 * n);
  const double ke0 = engine.kinetic_energy();
  EXPECT_NEAR(ke0 / n, 1.0, 4.0 / std::sqrt(static_cast<double>(n)));

  ContactCheck check;
  engine.attach(&check);
  const RunResult r = engine.run({.collisions = 20ULL * n});
  EXPECT_EQ(r.reason, StopReason::kCollisions);
  EXPECT_EQ(check.pairs, 20ULL * n);
  EXPECT_LT(check.worst, 1e-10);  // no collision closer than the sum of radii
  EXPECT_GE(min_relative_gap(engine.snapshot(), scene), -1e-10);
  EXPECT_NEAR(engine.kinetic_energy(), ke0, 1e-11 * ke0);  // mu = 1: energy to rounding
  EXPECT_NEAR(engine.packing_fraction(), eta, 1e-12);
}

// The reduced pressure from the collision virial, grown slowly through the
// fluid: at eta = 0.5 it matches the hard-disk equation of state of Henderson,
// Mol. Phys. 30, 971 (1975), Z = (1 + eta^2/8) / (1 - eta)^2 = 4.125 (good to
// ~1% in the fluid), within 3 of its reported errors plus that 1%.
TEST(Compress, ReducedPressureMatchesTheHardDiskEquationOfState) {
  Scene scene = parse_scene(periodic_toml(500, 0.0, 0.5, "start = \"random\"\ngrowth_rate = 0.001\n"), "eos.toml");
  const CompressResult c = compress_state(scene);
  ASSERT_EQ(c.report.outcome, CompressOutcome::kReached);
  const double henderson = (1 + 0.5 * 0.5 / 8) / (0.5 * 0.5);
  ASSERT_TRUE(std::isfinite(c.report.reduced_pressure_err));
  EXPECT_NEAR(c.report.reduced_pressure, henderson, 3 * c.report.reduced_pressure_err + 0.01 * henderson);
}

// Engine(scene) starts from exactly the state compress_state(scene) returns.
TEST(Compress, EngineStartsFromCompressState) {
  const Scene scene = parse_scene(periodic_toml(200, 0.1, 0.8), "same.toml");
  const CompressResult c = compress_state(scene);
  ASSERT_EQ(c.report.outcome, CompressOutcome::kReached);
  const Snapshot s = Engine(scene).snapshot();
  ASSERT_EQ(s.r.size(), c.grains.size());
  for (std::size_t i = 0; i < c.grains.size(); ++i) {
    EXPECT_EQ(s.r[i].x, c.grains[i].r.x);
    EXPECT_EQ(s.r[i].y, c.grains[i].r.y);
    EXPECT_EQ(s.v[i].x, c.grains[i].v.x);
    EXPECT_EQ(2 * s.radius[i], c.grains[i].diameter);
  }
}

// A 50:50 bidisperse mixture of diameter ratio 1.4 grown from a random start
// until it jams. Reference: O'Hern, Silbert, Liu & Nagel, Phys. Rev. E 68,
// 011306 (2003) give phi_J = 0.842 for this mixture in 2-D (N -> infinity;
// soft disks quenched from random states). Tolerance 0.01: the LS jamming
// density depends on the protocol and rate (it rises as the growth slows:
// Skoge et al. 2006; measured here 0.81 at growth_rate 0.3, next test), so
// only agreement at the 1% level is expected from a different protocol; the
// sample-to-sample spread at N = 500 is far smaller (sd 0.0012 over seeds 1-6).
TEST(CompressJamming, BidisperseJamsNearRandomClosePacking) {
  const int n = 500;
  std::vector<double> d(n);
  for (int i = 0; i < n; ++i) d[i] = (i % 2 ? 2.8 : 2.0) / 1.2;  // 1:1.4, mean diameter 2
  double area = 0;
  for (double x : d) area += std::numbers::pi * x * x / 4;
  Scene scene;
  scene.source = "bidisperse";
  scene.domain = DomainKind::kPeriodic;
  scene.sieve = false;
  scene.gravity = {0, 0};
  scene.grains = n;
  scene.eps_d = 0.2;                                   // d_max = 2.6 holds the large grains (2.333)
  scene.width = scene.height = std::sqrt(area / 0.9);  // the target 0.9 lies above jamming
  scene.init = InitKind::kCompress;
  scene.init_start = InitStart::kRandom;
  scene.init_growth_rate = 0.01;
  double slow = 0, fast = 0;
  {
    const CompressResult c = compress_state(scene, d);
    ASSERT_EQ(c.report.outcome, CompressOutcome::kJammed) << c.report.message;
    EXPECT_NEAR(c.report.target_packing_fraction, 0.9, 1e-12);
    EXPECT_NEAR(c.report.packing_fraction, 0.842, 0.01);
    EXPECT_GE(c.report.reduced_pressure, kJamPressure);
    EXPECT_NE(c.report.message.find("jammed at packing fraction"), std::string::npos) << c.report.message;
    // The jammed state holds no overlap at the reached diameters.
    Snapshot s;
    for (const auto& g : c.grains) {
      s.r.push_back(g.r);
      s.radius.push_back(0.5 * g.diameter);
    }
    EXPECT_NEAR(area_of(s) / (scene.width * scene.height), c.report.packing_fraction, 1e-12);
    EXPECT_GE(min_relative_gap(s, scene), -1e-12);
    slow = c.report.packing_fraction;
  }
  // Faster growth jams lower (Skoge et al. 2006, Fig. 2 in 3-D; the same in 2-D):
  // measured 0.81 at 0.3 against 0.844 at 0.01; asserted by 10 of the spread above.
  scene.init_growth_rate = 0.3;
  const CompressResult c = compress_state(scene, d);
  ASSERT_EQ(c.report.outcome, CompressOutcome::kJammed);
  fast = c.report.packing_fraction;
  EXPECT_LT(fast, slow - 0.012);
}

// Equal disks order: grown slowly from a random start they jam well above
// the disordered ~0.84 of the mixture above, toward the hexagonal
// pi / sqrt(12) = 0.9069 that bounds them (measured 0.868-0.891 over seeds
// 1-3 at growth_rate 0.01 with N = 500; the polycrystal's grain boundaries
// keep it below 0.9069).
TEST(CompressJamming, MonodisperseDisksOrderAboveTheGlass) {
  const int n = 500;
  Scene scene = parse_scene(periodic_toml(n, 0.0, 0.905, "start = \"random\"\n"), "mono.toml");
  const CompressResult c = compress_state(scene);
  ASSERT_EQ(c.report.outcome, CompressOutcome::kJammed) << c.report.message;
  EXPECT_GT(c.report.packing_fraction, 0.86);
  EXPECT_LT(c.report.packing_fraction, std::numbers::pi / std::sqrt(12.0));
  // Engine(scene) refuses the scene with the same message, naming the density.
  try {
    Engine e(scene);
    FAIL() << "a jammed growth was accepted";
  } catch (const SceneError& e) {
    EXPECT_EQ(std::string(e.what()), c.report.message);
    char buf[16];
    std::snprintf(buf, sizeof buf, "%.4f", c.report.packing_fraction);
    EXPECT_NE(std::string(e.what()).find(buf), std::string::npos) << e.what();
  }
}

// Walls: a box and a chute (grown between the walls, the floor and a lid at
// the fill height, without gravity; then run under gravity).
TEST(Compress, BoxAndChuteAt080) {
  for (const char* kind : {"box", "chute"}) {
    SCOPED_TRACE(kind);
    std::ostringstream os;
    os.precision(17);
    const int n = 400;
    const bool chute = std::string(kind) == "chute";
    const double w = chute ? 30.0 : side(n, 0.1, 0.8);
    const double h = chute ? 100.0 : w;
    os << "[domain]\nkind = \"" << kind << "\"\nwidth = " << w << "\nheight = " << h << "\n"
       << (chute ? "gravity = [0.0, -1.0]\n[sieve]\np = 1.0\n" : "gravity = [0.0, -1.0]\n") << "[grains]\ncount = " << n
       << "\n[collisions]\nmu = 0.9\nmu_wall = 0.9\n"
       << "[init]\nkind = \"compress\"\npacking_fraction = 0.8\n";
    const Scene scene = parse_scene(os.str(), std::string(kind) + ".toml");
    Engine engine(scene);
    const CompressReport* rep = engine.compress_report();
    ASSERT_NE(rep, nullptr);
    ASSERT_EQ(rep->outcome, CompressOutcome::kReached);
    const Snapshot s = engine.snapshot();
    const double region = chute ? rep->region_height : h;
    EXPECT_NEAR(area_of(s) / (w * region), rep->packing_fraction, 1e-12);
    if (chute) {
      EXPECT_NEAR(rep->packing_fraction, 0.8, 1e-12);  // the fill height makes it exact
    } else {
      EXPECT_NEAR(rep->packing_fraction, 0.8, 4 * 0.8 * 0.1 / std::sqrt(static_cast<double>(n)));
    }
    for (std::size_t i = 0; i < s.r.size(); ++i) {  // inside the walls, above the floor, below the lid
      const double r = s.radius[i];
      EXPECT_GE(s.r[i].x - r, -0.5 * w - 1e-9);
      EXPECT_LE(s.r[i].x + r, 0.5 * w + 1e-9);
      EXPECT_GE(s.r[i].y - r, -1e-9);
      EXPECT_LE(s.r[i].y + r, region + 1e-9);
    }
    EXPECT_GE(min_relative_gap(s, scene), -1e-12);
    ContactCheck check;
    engine.attach(&check);
    engine.run({.collisions = 10ULL * n});
    EXPECT_LT(check.worst, 1e-10);
    EXPECT_GE(min_relative_gap(engine.snapshot(), scene), -1e-10);
  }
}

void expect_refused(const std::string& toml, const std::string& key, const std::string& what = "") {
  try {
    parse_scene(toml, "bad.toml");
    ADD_FAILURE() << "accepted:\n" << toml;
  } catch (const SceneError& e) {
    const std::string m = e.what();
    EXPECT_EQ(m.rfind("bad.toml: " + key, 0), 0u) << m;
    if (!what.empty()) {
      EXPECT_NE(m.find(what), std::string::npos) << m;
    }
  }
}

TEST(CompressKeys, BadValuesRefusedAtLoadNamingTheKey) {
  // Above what any disk packing reaches, and below zero.
  expect_refused(periodic_toml(100, 0.1, 0.95), "init.packing_fraction = 0.95", "0.9069");
  std::string t = periodic_toml(100, 0.1, 0.8);
  expect_refused(t + "growth_rate = 0.0\n", "init.growth_rate = 0", "(0, 1]");
  expect_refused(t + "growth_rate = 2.0\n", "init.growth_rate = 2", "(0, 1]");
  expect_refused(t + "max_events = 0\n", "init.max_events = 0", ">= 1");
  expect_refused(t + "start = \"hex\"\n", "init.start = \"hex\"", "random, lattice");
  // A negative fraction.
  std::string neg = t;
  neg.replace(neg.find("packing_fraction = 0.8"), 22, "packing_fraction = -0.1");
  expect_refused(neg, "init.packing_fraction = -0.1", ">= 0");
  // A periodic domain's fraction is set by the count: a mismatch names the count that fits.
  std::string wrong = t;
  wrong.replace(wrong.find("packing_fraction = 0.8"), 22, "packing_fraction = 0.6");
  expect_refused(wrong, "init.packing_fraction = 0.6", "needs grains.count = 75");
  // A chute needs the fraction, and the fill height must fit under the ceiling.
  const std::string chute =
      "[domain]\nwidth = 20.0\nheight = 40.0\n[sieve]\np = 1.0\n[grains]\ncount = 100\n[init]\nkind = \"compress\"\n";
  expect_refused(chute, "init.packing_fraction = 0", "must be given");
  expect_refused(chute + "packing_fraction = 0.3\n", "init.packing_fraction = 0.3", "> domain.height = 40");
  // A valid scene still parses, and the keys are read.
  const Scene ok = parse_scene(t + "growth_rate = 0.05\nmax_events = 1000\nstart = \"random\"\n", "ok.toml");
  EXPECT_EQ(ok.init, InitKind::kCompress);
  EXPECT_EQ(ok.init_growth_rate, 0.05);
  EXPECT_EQ(ok.init_max_events, 1000u);
  EXPECT_EQ(ok.init_start, InitStart::kRandom);
}

// Bounded work: the growth stops at init.max_events with a message naming it.
TEST(CompressKeys, EventLimitStopsWithAMessage) {
  const Scene scene = parse_scene(periodic_toml(200, 0.1, 0.8, "max_events = 1000\n"), "limit.toml");
  const CompressResult c = compress_state(scene);
  EXPECT_EQ(c.report.outcome, CompressOutcome::kEventLimit);
  EXPECT_EQ(c.report.events, 1000u);
  EXPECT_LT(c.report.packing_fraction, c.report.target_packing_fraction);
  try {
    Engine e(scene);
    FAIL() << "an unfinished growth was accepted";
  } catch (const SceneError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("limit.toml: init.max_events = 1000:", 0), 0u) << e.what();
  }
}

// `granular run` prints what the growth reached and puts it in the summary.
TEST(CompressCli, RunReportsInitPackingFractionAndPressure) {
  const std::string tool = GRANULAR_BINARY_DIR "/tools/granular";
  if (!fs::exists(tool)) GTEST_SKIP() << "no " << tool << " (the CLI is not built)";
  const fs::path dir = fs::temp_directory_path() / ("granular-compress-test-" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path scene = dir / "dense.toml", summary = dir / "summary.json", out = dir / "out.txt";
  {
    std::ofstream f(scene);
    f << periodic_toml(300, 0.1, 0.85);
  }
  const std::string cmd = "'" + tool + "' run '" + scene.string() + "' --collisions 3000 --summary '" +
                          summary.string() + "' >'" + out.string() + "' 2>&1";
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  std::ifstream in(summary);
  const nlohmann::json j = nlohmann::json::parse(in);
  const Scene parsed = load_scene(scene.string());
  const CompressResult c = compress_state(parsed);
  EXPECT_EQ(j["init_packing_fraction"].get<double>(), c.report.packing_fraction);
  EXPECT_EQ(j["init_reduced_pressure"].get<double>(), c.report.reduced_pressure);
  EXPECT_EQ(j["init_reduced_pressure_err"].get<double>(), c.report.reduced_pressure_err);
  EXPECT_EQ(j["init_events"].get<std::uint64_t>(), c.report.events);
  std::ifstream text(out);
  std::stringstream ss;
  ss << text.rdbuf();
  EXPECT_NE(ss.str().find("init (compress):"), std::string::npos) << ss.str();
  fs::remove_all(dir);
}

}  // namespace
