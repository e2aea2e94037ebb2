// granular report and tools/reproduce.sh --quick (docs/reproduce.md).
//
// Runs the quick reproduction once (W = 50: 2e6 + 3e6 collisions, W = 100:
// 2e6 + 1.5e6; about 20 s on two cores) and checks what it leaves: every
// figure as a valid PNG, table.json with the five keys and finite numbers,
// the page embedding every figure, report.md with the commands. Then the
// report's handling of bad and incomplete inputs.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <vector>

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const std::string kTool = GRANULAR_BINARY_DIR "/tools/granular";
const std::string kReproduce = GRANULAR_SOURCE_DIR "/tools/reproduce.sh";
const std::string kChute = GRANULAR_SOURCE_DIR "/data/scenes/chute-w50-mu0.9-p0.5.toml";

// Every figure the report writes (docs/reproduce.md).
const std::vector<std::string> kFigures = {"fig1a_snapshot.png",   "fig1b_velocity.png",    "fig1c_fluctuations.png",
                                           "fig1d_density.png",    "fig2a_correlation.png", "fig2b_free_times.png",
                                           "fig2b_free_paths.png", "fig2c_diffusion.png",   "fig3a_sigma_yy.png",
                                           "fig3b_sigma_xy.png",   "fig3c_balance.png",     "fig3d_heat_flux.png",
                                           "fig_paper.png"};

// Every table entry, and the estimator each one needs ("" = the run itself).
const std::vector<std::pair<std::string, std::string>> kEntries = {{"alpha", "free-times"},
                                                                   {"path_alpha", "free-times"},
                                                                   {"packing_fraction_over_close_packing", "profiles"},
                                                                   {"dy_sigma_yy", "stress"},
                                                                   {"shear_carries_weight", "stress"},
                                                                   {"kappa_over_rho_fc", "energy"},
                                                                   {"lateral_motion_radii", "diffusion"},
                                                                   {"collisions_discarded", ""},
                                                                   {"collisions_tracked", ""},
                                                                   {"collisions_per_grain", ""},
                                                                   {"passes_through_system", ""}};

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// 'text' for the shell (built by appending: GCC 12 warns falsely (-Wrestrict) on "'" + std::string).
std::string q(const std::string& text) {
  std::string r(1, '\'');
  r.append(text);
  r.push_back('\'');
  return r;
}

struct Result {
  int rc = -1;
  std::string out, err;
};

Result shell(const std::string& command, const fs::path& dir) {
  const fs::path o = dir / "stdout.txt", e = dir / "stderr.txt";
  const int status = std::system((command + " >'" + o.string() + "' 2>'" + e.string() + "' </dev/null").c_str());
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, slurp(o), slurp(e)};
}

// A PNG: the 8-byte signature, then the IHDR chunk with nonzero width and height.
void expect_png(const fs::path& p) {
  ASSERT_TRUE(fs::is_regular_file(p)) << p;
  const std::string b = slurp(p);
  ASSERT_GE(b.size(), 33u) << p;
  EXPECT_EQ(b.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8)) << p;
  EXPECT_EQ(b.substr(12, 4), "IHDR") << p;
  auto be32 = [&](std::size_t at) {
    return (std::uint32_t(std::uint8_t(b[at])) << 24) | (std::uint32_t(std::uint8_t(b[at + 1])) << 16) |
           (std::uint32_t(std::uint8_t(b[at + 2])) << 8) | std::uint32_t(std::uint8_t(b[at + 3]));
  };
  EXPECT_GT(be32(16), 0u) << p << " width";
  EXPECT_GT(be32(20), 0u) << p << " height";
  EXPECT_GT(b.size(), 2000u) << p << ": too small to hold a plot";
}

std::set<std::string> registered_estimators(const fs::path& dir) {
  const Result r = shell(q(kTool) + " estimate --list", dir);
  std::set<std::string> names;
  std::istringstream in(r.out);
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream w(line);
    std::string n;
    if (w >> n) names.insert(n);
  }
  return names;
}

bool is_number_or_null(const json& v) { return v.is_null() || (v.is_number() && std::isfinite(v.get<double>())); }

class QuickReproduce : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("granular-report-test-" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    out_ = dir_ / "quick";
    // The scenes' own seeds, exactly what a user's `tools/reproduce.sh --quick` runs.
    result_ = shell(q(kReproduce) + " --quick --out " + q(out_.string()) + " --granular " + q(kTool), dir_);
    registered_ = registered_estimators(dir_);
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  static inline fs::path dir_, out_;
  static inline Result result_;
  static inline std::set<std::string> registered_;
  // The checks below share one quick reproduction. Under ctest every TEST is
  // its own process, so they are one TEST (EndToEnd) calling each in turn:
  // the reproduction (~40 s) runs once, not once per check.
  void RunsAndWritesEveryFigureAsPng();
  void TableHasTheFiveKeysAndFiniteNumbers();
  void CountsAreTheRunsOwn();
  void EveryFigureHasDataUnlessItsEstimatorIsMissingFromTheBuild();
  void PageEmbedsEveryFigureAndReportMdHasTheCommands();
};

void QuickReproduce::RunsAndWritesEveryFigureAsPng() {
  ASSERT_EQ(result_.rc, 0) << result_.err;
  for (const auto& f : kFigures) expect_png(out_ / f);
}

void QuickReproduce::TableHasTheFiveKeysAndFiniteNumbers() {
  ASSERT_EQ(result_.rc, 0) << result_.err;
  const json t = json::parse(slurp(out_ / "table.json"));  // throws on NaN/Infinity: not JSON
  ASSERT_TRUE(t.is_array());
  std::set<std::string> names;
  for (const auto& r : t) {
    for (const char* k : {"name", "paper", "value", "error", "agrees"})
      ASSERT_TRUE(r.contains(k)) << r.dump() << " " << k;
    const std::string name = r["name"];
    names.insert(name);
    EXPECT_TRUE(is_number_or_null(r["value"])) << name;
    EXPECT_TRUE(is_number_or_null(r["error"])) << name;
    EXPECT_TRUE(r["agrees"].is_null() || r["agrees"].is_boolean()) << name;
    if (r["value"].is_null()) {
      EXPECT_TRUE(r["agrees"].is_null()) << name << ": no value, yet agrees is set";
    }
    // Every row says whether its error converged, and an unconverged one never decides.
    ASSERT_TRUE(r.contains("converged") && r["converged"].is_boolean()) << r.dump();
    if (!r["converged"].get<bool>()) {
      EXPECT_TRUE(r["agrees"].is_null()) << name << ": error not converged, yet agrees is set";
    }
    if (r["error"].is_number()) {
      EXPECT_GE(r["error"].get<double>(), 0.0) << name;
    }
  }
  for (const auto& [name, estimator] : kEntries) {
    ASSERT_TRUE(names.count(name)) << "table.json lacks " << name;
    const auto it = std::find_if(t.begin(), t.end(), [&](const json& r) { return r["name"] == name; });
    // Every quantity whose estimator this build has must be measured in the quick run.
    if (estimator.empty() || registered_.count(estimator)) {
      EXPECT_TRUE((*it)["value"].is_number()) << name << " not measured: " << (*it).dump();
    }
  }
}

void QuickReproduce::CountsAreTheRunsOwn() {
  ASSERT_EQ(result_.rc, 0) << result_.err;
  const json t = json::parse(slurp(out_ / "table.json"));
  auto value = [&](const std::string& n) {
    for (const auto& r : t) {
      if (r["name"] == n) return r["value"].get<double>();
    }
    return std::nan("");
  };
  // Exact: the quick mode's 2e6 discarded + 3e6 tracked collisions of 3100 grains.
  EXPECT_EQ(value("collisions_discarded"), 2e6);
  EXPECT_EQ(value("collisions_tracked"), 3e6);
  EXPECT_DOUBLE_EQ(value("collisions_per_grain"), 3e6 / 3100.0);
  // Far from the paper's 1e6 per grain: the quick mode must say it does not agree.
  for (const auto& r : t) {
    if (r["name"] == "collisions_per_grain") {
      EXPECT_EQ(r["agrees"], false);
    }
  }
}

void QuickReproduce::EveryFigureHasDataUnlessItsEstimatorIsMissingFromTheBuild() {
  ASSERT_EQ(result_.rc, 0) << result_.err;
  const json figs = json::parse(slurp(out_ / "figures.json"));
  ASSERT_EQ(figs.size(), kFigures.size());
  for (const auto& f : figs) {
    // tools/reproduce.sh --quick passes --quick: every figure says so on itself.
    bool quick = false;
    for (const auto& n : f["notes"]) quick = quick || n.get<std::string>().rfind("quick run", 0) == 0;
    EXPECT_TRUE(quick) << f.dump();
    if (f["measured"].get<bool>()) continue;
    for (const auto& note : f["missing"]) {
      const std::string n = note;
      bool names_missing_estimator = false;
      for (const char* e : {"free-times", "diffusion", "correlation"}) {
        if (!registered_.count(e) && n.find(e) != std::string::npos) names_missing_estimator = true;
      }
      EXPECT_TRUE(names_missing_estimator) << f["file"] << ": " << n;
    }
  }
}

void QuickReproduce::PageEmbedsEveryFigureAndReportMdHasTheCommands() {
  ASSERT_EQ(result_.rc, 0) << result_.err;
  const std::string page = slurp(out_ / "index.html");
  for (const auto& f : kFigures) EXPECT_NE(page.find("<img src=\"" + f + "\""), std::string::npos) << f;
  EXPECT_NE(page.find("table.json"), std::string::npos);
  const std::string md = slurp(out_ / "report.md");
  EXPECT_NE(md.find("| step | wall s | command |"), std::string::npos);
  EXPECT_NE(md.find("granular run "), std::string::npos);
  EXPECT_NE(md.find("--transient 2e6 --collisions 3e6"), std::string::npos);
  EXPECT_NE(md.find("granular report "), std::string::npos);
}

TEST_F(QuickReproduce, EndToEnd) {
  {
    SCOPED_TRACE("RunsAndWritesEveryFigureAsPng");
    RunsAndWritesEveryFigureAsPng();
  }
  {
    SCOPED_TRACE("TableHasTheFiveKeysAndFiniteNumbers");
    TableHasTheFiveKeysAndFiniteNumbers();
  }
  {
    SCOPED_TRACE("CountsAreTheRunsOwn");
    CountsAreTheRunsOwn();
  }
  {
    SCOPED_TRACE("EveryFigureHasDataUnlessItsEstimatorIsMissingFromTheBuild");
    EveryFigureHasDataUnlessItsEstimatorIsMissingFromTheBuild();
  }
  {
    SCOPED_TRACE("PageEmbedsEveryFigureAndReportMdHasTheCommands");
    PageEmbedsEveryFigureAndReportMdHasTheCommands();
  }
}

class ReportInputs : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("granular-report-inputs-" + std::to_string(getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  Result report(const std::string& args) const { return shell(q(kTool) + " report " + args, dir_); }
  static int lines(const std::string& s) { return static_cast<int>(std::count(s.begin(), s.end(), '\n')); }
  fs::path dir_;
};

TEST_F(ReportInputs, BadResultsFileGivesOneLineNamingIt) {
  const fs::path text = dir_ / "results.h5";
  std::ofstream(text) << "not hdf5\n";
  Result r = report(q(text.string()) + " --out " + q((dir_ / "o").string()));
  EXPECT_NE(r.rc, 0);
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find(text.string() + ": not an HDF5 file"), std::string::npos) << r.err;

  r = report(q((dir_ / "missing.h5").string()) + " --out " + q((dir_ / "o").string()));
  EXPECT_NE(r.rc, 0);
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("missing.h5: no such file"), std::string::npos) << r.err;

  // An HDF5 file of another kind: a checkpoint.
  const fs::path cp = dir_ / "state.h5";
  const Result run =
      shell(q(kTool) + " run " + q(kChute) + " --collisions 1e4 --quiet --checkpoint " + q(cp.string()), dir_);
  ASSERT_EQ(run.rc, 0) << run.err;
  r = report(q(cp.string()) + " --out " + q((dir_ / "o").string()));
  EXPECT_NE(r.rc, 0);
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find(cp.string() + ": this is a checkpoint, not a results file"), std::string::npos) << r.err;
}

TEST_F(ReportInputs, MissingEstimatorsAreNotedNotFatal) {
  // Only profiles: the stress, energy, ... figures must still be written, saying what to run.
  const fs::path res = dir_ / "profiles.h5";
  const Result run = shell(q(kTool) + " run " + q(kChute) +
                               " --transient 2e5 --collisions 2e5 --quiet --estimators profiles --set slices=100"
                               " --set window=0.2 --out " +
                               q(res.string()),
                           dir_);
  ASSERT_EQ(run.rc, 0) << run.err;
  const fs::path out = dir_ / "o";
  const Result r = report(q(res.string()) + " --out " + q(out.string()));
  ASSERT_EQ(r.rc, 0) << r.err;
  for (const auto& f : kFigures) expect_png(out / f);
  const json t = json::parse(slurp(out / "table.json"));
  for (const auto& e : t) {
    if (e["name"] == "dy_sigma_yy" || e["name"] == "kappa_over_rho_fc") {
      EXPECT_TRUE(e["value"].is_null()) << e.dump();
      EXPECT_TRUE(e["agrees"].is_null()) << e.dump();
    }
    if (e["name"] == "packing_fraction_over_close_packing") {
      EXPECT_TRUE(e["value"].is_number()) << e.dump();
    }
  }
  const json figs = json::parse(slurp(out / "figures.json"));
  for (const auto& f : figs) {
    if (f["file"] == "fig3a_sigma_yy.png") {
      EXPECT_FALSE(f["measured"].get<bool>());
      EXPECT_NE(f["missing"][0].get<std::string>().find("--estimators ...,stress"), std::string::npos) << f.dump();
    }
    if (f["file"] == "fig1b_velocity.png") {
      EXPECT_TRUE(f["measured"].get<bool>()) << f.dump();
    }
    // No checkpoint given: the snapshot says how to get one.
    if (f["file"] == "fig1a_snapshot.png") {
      EXPECT_FALSE(f["measured"].get<bool>());
    }
  }
}

}  // namespace
