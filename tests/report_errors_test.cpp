// `granular report` and error bars (docs/reproduce.md "Table entries", docs/cli.md
// "granular report"): synthetic results files whose values, errors and
// block-averaging flags (X_converged) are written here, and a fit JSON written
// by hand, so every expected verdict follows from the construction and the
// reference entries of data/reference/denniston-li-1999.toml:
//   packing_fraction_over_close_packing: abs, |v - 0.90| <= 0.05
//   dy_sigma_yy: factor 3 around 0.014, i.e. [0.00467, 0.042]
//   shear_carries_weight: greater than 0.5
//   alpha, path_alpha: sigma, |v - 2.75| < 2 hypot(error, 0.05)
//   kappa_over_rho_fc: interval, 1 inside the 90% interval
//   lateral_motion_radii: factor 3 around 1
// Checked: a row whose error is not converged, NaN or missing is `agrees: null`
// ("undetermined"); the interval shown is the one that decides; figures say on
// themselves when their errors did not converge, when points have no error bar,
// and when the run was a quick one.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "synthetic_results.hpp"

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const std::string kTool = GRANULAR_BINARY_DIR "/tools/granular";
constexpr double kZ90 = 1.6448536269514722;            // the standard normal's 95% quantile: 90% two-sided
constexpr double kClosePacking = 0.90689968211710892;  // pi / (2 sqrt 3), hexagonal close packing in 2-D

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

class ReportErrors : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("granular-report-errors-" + std::to_string(getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  // A results file of the W = 50 chute's layout with the report's inputs at y = 100.
  // flag: the X_converged value of every statistical result (cells with a NaN error: 0).
  std::string results(const std::string& name, int flag) const {
    const std::string file = (dir_ / name).string();
    Writer w(file);
    w.group("/scene");
    w.attr("/scene", "name", "synthetic");
    w.attr("/scene", "width", "50");
    w.attr("/scene", "height", "300");
    const std::size_t nx = 25;
    std::vector<double> x(nx);
    for (std::size_t i = 0; i < nx; ++i) x[i] = -24.0 + 2.0 * double(i);
    const std::vector<std::int64_t> one{flag};
    for (const char* est : {"profiles", "stress"}) {
      const std::string r = std::string("/estimators/") + est + "/results/";
      w.group(std::string("/estimators/") + est + "/results");
      w.f64(r + "x", x, "length");
      w.f64(r + "slice_y", std::vector<double>{100.0}, "length");
    }
    const std::string p = "/estimators/profiles/results/", s = "/estimators/stress/results/";
    // Packing: 0.82 / 0.9069 = 0.904, 90% interval +- 0.0018: inside [0.85, 0.95].
    w.f64(p + "slice_bulk_packing_fraction", {1}, std::vector<double>{0.82});
    w.f64(p + "slice_bulk_packing_fraction_err", {1}, std::vector<double>{0.001});
    w.i64(p + "slice_bulk_packing_fraction_converged", {1}, one);
    // Density across the chute: cells 0, 12, 24 without an error bar (NaN).
    std::vector<double> rho(nx, 0.8), rho_err(nx, 0.01);
    std::vector<std::int64_t> rho_conv(nx, flag);
    for (std::size_t i : {0u, 12u, 24u}) rho_err[i] = std::nan(""), rho_conv[i] = 0;
    w.f64(p + "slice_density", {1, nx}, rho);
    w.f64(p + "slice_density_err", {1, nx}, rho_err);
    w.i64(p + "slice_density_converged", {1, nx}, rho_conv);
    // d_y sigma_yy = 0.5 +- 0.01: the whole interval above 0.042 (paper 0.014 x 3).
    w.f64(s + "slice_bulk_dy_sigma_yy", {1}, std::vector<double>{0.5});
    w.f64(s + "slice_bulk_dy_sigma_yy_err", {1}, std::vector<double>{0.01});
    w.i64(s + "slice_bulk_dy_sigma_yy_converged", {1}, one);
    // Shear fraction 0.52 +- 0.05: the interval [0.44, 0.60] straddles 0.5.
    w.f64(s + "slice_bulk_shear_fraction", {1}, std::vector<double>{0.52});
    w.f64(s + "slice_bulk_shear_fraction_err", {1}, std::vector<double>{0.05});
    w.i64(s + "slice_bulk_shear_fraction_converged", {1}, one);
    // Lateral motion 1.2 with a NaN error, flagged `flag`: never decided.
    w.group("/estimators/diffusion/results");
    const std::string d = "/estimators/diffusion/results/";
    w.f64(d + "exit_abs_dx", {}, std::vector<double>{1.2});
    w.f64(d + "exit_abs_dx_err", {}, std::vector<double>{std::nan("")});
    w.i64(d + "exit_abs_dx_converged", {}, one);
    return file;
  }

  // The fit JSON (granular fit --json's keys). alpha 2.76 in [2.60, 2.80]; path_alpha 2.90 in
  // [2.70, 2.95] with an asymptotic sigma 0.018 far narrower than that interval; kappa/(rho f_c)
  // 1.1 +- 0.05, interval 1.1 -+ 1.645 x 0.05 = [1.018, 1.182].
  std::string fit(const std::string& name, bool converged) const {
    json j;
    j["level"] = 0.9;
    j["alpha"] = 2.76, j["alpha_sigma"] = 0.018, j["alpha_low"] = 2.60, j["alpha_high"] = 2.80;
    j["alpha_xmin"] = 0.02, j["alpha_source"] = "raw", j["alpha_converged"] = converged;
    j["path_alpha"] = 2.90, j["path_alpha_sigma"] = 0.018, j["path_alpha_low"] = 2.70, j["path_alpha_high"] = 2.95;
    j["path_alpha_xmin"] = 0.04, j["path_alpha_source"] = "raw", j["path_alpha_converged"] = converged;
    j["kappa"] = 1.0, j["kappa_low"] = 0.9, j["kappa_high"] = 1.1;
    j["kappa_over_rho_fc"] = 1.1, j["kappa_over_rho_fc_sigma"] = 0.05;
    j["kappa_over_rho_fc_low"] = 1.1 - kZ90 * 0.05, j["kappa_over_rho_fc_high"] = 1.1 + kZ90 * 0.05;
    j["kappa_over_rho_fc_converged"] = converged;
    const std::string why = converged ? "" : "synthetic: not converged";
    j["convergence"] = {{"alpha", {{"converged", converged}, {"why", why}}},
                        {"path_alpha", {{"converged", converged}, {"why", why}}},
                        {"kappa_over_rho_fc", {{"converged", converged}, {"why", why}}}};
    const std::string file = (dir_ / name).string();
    std::ofstream(file) << j.dump(1);
    return file;
  }

  struct Report {
    int rc = -1;
    std::string err;
    json table, figures;
    std::string page;
  };
  Report report(const std::string& results, const std::string& fit, const std::string& out,
                const std::string& extra = "") const {
    const fs::path o = dir_ / out, e = dir_ / (out + ".err");
    const std::string cmd = "'" + kTool + "' report '" + results + "' --fit '" + fit + "' --out '" + o.string() + "' " +
                            extra + " >/dev/null 2>'" + e.string() + "' </dev/null";
    const int status = std::system(cmd.c_str());
    Report r;
    r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.err = slurp(e);
    if (r.rc == 0) {
      r.table = json::parse(slurp(o / "table.json"));
      r.figures = json::parse(slurp(o / "figures.json"));
      r.page = slurp(o / "index.html");
    }
    return r;
  }
  static const json& row(const json& table, const std::string& name) {
    for (const json& r : table)
      if (r["name"] == name) return r;
    throw std::runtime_error("table.json has no " + name);
  }
  static const json& figure(const json& figures, const std::string& file) {
    for (const json& f : figures)
      if (f["file"] == file) return f;
    throw std::runtime_error("figures.json has no " + file);
  }
  static bool has_note(const json& f, const std::string& text) {
    for (const json& n : f["notes"])
      if (n.get<std::string>().find(text) != std::string::npos) return true;
    return false;
  }
  fs::path dir_;
};

TEST_F(ReportErrors, NotConvergedErrorsAreUndetermined) {
  const Report r = report(results("unconverged.h5", 0), fit("fit.json", false), "out");
  ASSERT_EQ(r.rc, 0) << r.err;
  // Every statistical row: not converged, so agrees null, whatever the values say.
  for (const char* name : {"alpha", "path_alpha", "packing_fraction_over_close_packing", "dy_sigma_yy",
                           "shear_carries_weight", "kappa_over_rho_fc", "lateral_motion_radii"}) {
    const json& e = row(r.table, name);
    ASSERT_TRUE(e.contains("converged")) << e.dump();
    EXPECT_EQ(e["converged"], false) << e.dump();
    EXPECT_TRUE(e["value"].is_number()) << e.dump();
    EXPECT_TRUE(e["agrees"].is_null()) << e.dump();
    EXPECT_EQ(e["verdict"], "undetermined") << e.dump();
    EXPECT_FALSE(e["converged_note"].get<std::string>().empty()) << e.dump();
  }
  EXPECT_EQ(row(r.table, "alpha")["converged_note"], "synthetic: not converged");
  // Rows without a measurement: converged false, agrees null.
  for (const char* name : {"collisions_tracked", "passes_through_system"}) {
    EXPECT_EQ(row(r.table, name)["converged"], false);
    EXPECT_TRUE(row(r.table, name)["agrees"].is_null());
    EXPECT_EQ(row(r.table, name)["verdict"], "not measured");
  }
  EXPECT_NE(r.page.find("undetermined"), std::string::npos);
  // The density figure: 25 points, none converged, 3 without an error bar.
  const json& f = figure(r.figures, "fig1d_density.png");
  EXPECT_TRUE(f["measured"].get<bool>()) << f.dump();
  EXPECT_FALSE(f["converged"].get<bool>()) << f.dump();
  EXPECT_TRUE(has_note(f, "errors not converged at 25 of 25 points: run longer")) << f.dump();
  EXPECT_TRUE(has_note(f, "hollow markers: 3 points without an error bar")) << f.dump();
  EXPECT_FALSE(has_note(f, "quick run")) << f.dump();
}

TEST_F(ReportErrors, ConvergedErrorsDecideWithTheIntervalShown) {
  const Report r = report(results("converged.h5", 1), fit("fit.json", true), "out", "--quick");
  ASSERT_EQ(r.rc, 0) << r.err;
  // alpha: error = half-width of the interval shown / z = (2.80 - 2.60) / (2 x 1.645).
  const json& a = row(r.table, "alpha");
  EXPECT_EQ(a["converged"], true) << a.dump();
  EXPECT_NEAR(double(a["error"]), 0.2 / (2 * kZ90), 1e-12) << a.dump();
  EXPECT_EQ(a["low"], 2.60);
  EXPECT_EQ(a["high"], 2.80);
  EXPECT_EQ(a["agrees"], true);  // |2.76 - 2.75| = 0.01 < 2 hypot(0.061, 0.05) = 0.16
  // path_alpha: the interval [2.70, 2.95] gives error 0.076 and |2.90 - 2.75| = 0.15 < 0.18: yes.
  // (The narrow asymptotic sigma 0.018 would have said no: 0.15 > 2 hypot(0.018, 0.05) = 0.106.)
  const json& pa = row(r.table, "path_alpha");
  EXPECT_NEAR(double(pa["error"]), 0.25 / (2 * kZ90), 1e-12) << pa.dump();
  EXPECT_EQ(pa["agrees"], true) << pa.dump();
  EXPECT_NE(pa["error_kind"].get<std::string>().find("decides"), std::string::npos) << pa.dump();
  // Packing: 0.82 / close packing, interval inside [0.85, 0.95].
  const json& pf = row(r.table, "packing_fraction_over_close_packing");
  EXPECT_EQ(pf["converged"], true) << pf.dump();
  EXPECT_NEAR(double(pf["value"]), 0.82 / kClosePacking, 1e-9);
  EXPECT_NEAR(double(pf["low"]), (0.82 - kZ90 * 0.001) / kClosePacking, 1e-9) << pf.dump();
  EXPECT_EQ(pf["agrees"], true) << pf.dump();
  // d_y sigma_yy: the whole interval above the factor-3 band: no.
  EXPECT_EQ(row(r.table, "dy_sigma_yy")["agrees"], false) << row(r.table, "dy_sigma_yy").dump();
  // Shear fraction 0.52 +- 0.05: the interval straddles 0.5: undetermined though converged.
  const json& sh = row(r.table, "shear_carries_weight");
  EXPECT_EQ(sh["converged"], true) << sh.dump();
  EXPECT_TRUE(sh["agrees"].is_null()) << sh.dump();
  EXPECT_EQ(sh["verdict"], "undetermined");
  EXPECT_NE(sh["agrees_note"].get<std::string>().find("straddles"), std::string::npos) << sh.dump();
  // kappa/(rho f_c): 1 is outside [1.018, 1.182]: no.
  EXPECT_EQ(row(r.table, "kappa_over_rho_fc")["agrees"], false);
  // A NaN error never decides, whatever its flag says.
  const json& lm = row(r.table, "lateral_motion_radii");
  EXPECT_TRUE(lm["error"].is_null()) << lm.dump();
  EXPECT_EQ(lm["converged"], false) << lm.dump();
  EXPECT_TRUE(lm["agrees"].is_null()) << lm.dump();
  // Figures: the three cells with a NaN error are the only unconverged points; --quick on every figure.
  const json& f = figure(r.figures, "fig1d_density.png");
  EXPECT_TRUE(has_note(f, "errors not converged at 3 of 25 points")) << f.dump();
  EXPECT_TRUE(has_note(f, "hollow markers: 3 points")) << f.dump();
  for (const json& g : r.figures) EXPECT_TRUE(has_note(g, "quick run")) << g.dump();
  EXPECT_NE(r.page.find("Quick run"), std::string::npos);
}

}  // namespace
