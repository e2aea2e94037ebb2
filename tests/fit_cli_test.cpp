// `granular fit` end to end (docs/cli.md "granular fit", docs/fits.md): a
// synthetic results file written here with the HDF5 C API in the documented
// layout (docs/format.md "Results files"; the free-times group as agreed with
// its estimator: state/raw_time, raw_path, raw_chord, raw_censored, raw_grain,
// raw_window, raw_dropped; results/tau_edges, tau_density, ..., flights) and
// an energy group whose Q_x = -kappa dT/dx is built in, run through the
// `granular` binary with --json. Known truths:
//   free times: Pareto with density exponent a = 2.75 above x_min = 1 (the
//     reported `alpha`, the paper's convention), so `alpha_survival` is 1.75;
//     30% of the flights uniform below 1 (a short-time cut-off), 2% cut by an
//     independent censoring time; free paths = 2 x free times (same exponent,
//     x_min = 2);
//   energy: rho nu = 0.75 (+- 0.01), slice y = 100: kappa = 4 rho nu = 3,
//     slice y = 50: kappa = rho nu = 0.75; Q and dT/dx with Gaussian noise of
//     the stated errors.
// Plus the refusals: missing file, not HDF5, HDF5 but not a results file,
// neither estimator, bad options (one line naming the file or option, exit 2).
#include "cli_test_util.hpp"

#include <gtest/gtest.h>
#include <hdf5.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

namespace {

using granular::test::kTool;
using granular::test::Result;
using granular::test::slurp;

namespace fs = std::filesystem;
using nlohmann::json;

std::size_t lines(const std::string& s) {
  std::size_t n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

// Uniform in [0, 1) from 53 bits (the standard distributions are implementation-defined).
}  // namespace

#include "synthetic_results.hpp"

namespace {

class FitCli : public granular::test::CliTest {
 protected:
  FitCli() : CliTest("granular-fit-cli") {}
  json read_json(const std::string& p) const { return json::parse(slurp(p)); }
};

constexpr std::size_t kSamples = 20000;

TEST_F(FitCli, RecoversPowerLawAndConductivity) {
  const std::string file = path("results.h5"), out = path("fit.json");
  {
    Writer w(file);
    write_free_times(w, make_free_times(kSamples, 20261213), true);
    // Energy seed 2: the pulls (kappa - 3)/sigma over seeds 1..20 have mean 0.21 and standard
    // deviation 1.17 (kappa/(rho nu): 0.23, 0.73); seed 7 is a 2.1 sigma draw whose 90%
    // interval misses 3 as 10% of draws do. The 3 sigma checks are what must hold at any seed.
    write_energy(w, 2);
  }
  const Result r = granular("fit '" + file + "' --json '" + out + "' --bootstrap 100 --gof 20 --threads 2");
  ASSERT_EQ(r.rc, 0) << r.err << r.out;
  EXPECT_EQ(r.err, "");
  EXPECT_NE(r.out.find("alpha is the density exponent"), std::string::npos) << r.out;  // the convention is stated
  EXPECT_NE(r.out.find("kappa (Q_x = -kappa dT/dx)"), std::string::npos) << r.out;
  const json j = read_json(out);
  // Free time. Truth (the generator): density exponent 2.75 (survival 1.75), x_min = 1.
  const double a = j["alpha"], lo = j["alpha_low"], hi = j["alpha_high"], s = j["alpha_sigma"];
  EXPECT_NEAR(a, 2.75, 3.0 * s);
  EXPECT_LE(lo, 2.75);  // the 90% group-bootstrap interval covers the truth
  EXPECT_GE(hi, 2.75);
  EXPECT_LT(lo, a);
  EXPECT_GT(hi, a);
  // sigma = (a - 1)/sqrt(n_tail) ~ 1.75/sqrt(14000) = 0.015 for the known tail size
  EXPECT_NEAR(s, 0.015, 0.003);
  EXPECT_NEAR(double(j["alpha_survival"]), a - 1.0, 1e-12);
  EXPECT_NEAR(double(j["alpha_survival_low"]), lo - 1.0, 1e-12);
  EXPECT_NEAR(double(j["alpha_survival_high"]), hi - 1.0, 1e-12);
  EXPECT_NEAR(double(j["alpha_survival_sigma"]), s, 1e-12);
  EXPECT_NEAR(double(j["alpha_density"]), a, 1e-12);  // the older key repeats alpha
  EXPECT_NEAR(double(j["fits"]["free_time"]["alpha_density"]["value"]), a, 1e-12);
  EXPECT_NEAR(double(j["fits"]["free_time"]["alpha_survival"]["value"]), a - 1.0, 1e-12);
  EXPECT_NEAR(double(j["alpha_xmin"]), 1.0, 0.1);
  EXPECT_EQ(j["alpha_source"], "raw");
  EXPECT_TRUE(j["alpha_converged"]);
  ASSERT_TRUE(j["alpha_p_value"].is_number());
  EXPECT_GT(double(j["alpha_p_value"]), 0.1);  // Pareto data: the power law is not ruled out
  const json& ft = j["fits"]["free_time"];
  EXPECT_EQ(ft["n"], kSamples);
  EXPECT_EQ(ft["n_groups"], 400);
  EXPECT_GT(int(ft["window"]["n_tail_censored"]), 0);
  EXPECT_EQ(ft["bootstrap_replicates"], 100);
  ASSERT_EQ(ft["comparisons"].size(), 3u);
  for (const json& c : ft["comparisons"]) {
    EXPECT_TRUE(c["alternative"].is_string());
    EXPECT_NE(c["verdict"], "alternative") << c.dump();  // none beats the true law
  }
  EXPECT_EQ(ft["comparisons"][1]["alternative"], "exponential");
  EXPECT_EQ(ft["comparisons"][1]["verdict"], "power law");
  // Free path = 2 x free time: same exponent, x_min near 2.
  const double pa = j["path_alpha"];
  EXPECT_NEAR(pa, 2.75, 3.0 * double(j["path_alpha_sigma"]));
  EXPECT_NEAR(double(j["path_alpha_survival"]), pa - 1.0, 1e-12);
  EXPECT_NEAR(double(j["path_alpha_xmin"]), 2.0, 0.2);
  // The paper's model: a Lomax law is not what was drawn; only that it ran and says its window,
  // and that the reported alpha_paper_model is its density exponent (alpha_survival + 1).
  EXPECT_TRUE(j["fits"]["paper_model"]["window"]["points"].is_number());
  if (j["alpha_paper_model"].is_number()) {
    EXPECT_NEAR(double(j["alpha_paper_model"]), double(j["fits"]["paper_model"]["alpha_survival"]["value"]) + 1.0,
                1e-12);
  }
  // Conductivity, slice y = 100 (the first): kappa = 3, kappa/(rho nu) = 4.
  const double k = j["kappa"], ks = j["kappa_sigma"];
  EXPECT_NEAR(k, 3.0, 3.0 * ks);
  EXPECT_LE(double(j["kappa_low"]), 3.0);
  EXPECT_GE(double(j["kappa_high"]), 3.0);
  const double c = j["kappa_over_rho_fc"];
  EXPECT_NEAR(c, 4.0, 3.0 * double(j["kappa_over_rho_fc_sigma"]));
  EXPECT_LE(double(j["kappa_over_rho_fc_low"]), 4.0);
  EXPECT_GE(double(j["kappa_over_rho_fc_high"]), 4.0);
  const json& cd = j["fits"]["conductivity"];
  EXPECT_EQ(cd["slice_y"], 100.0);
  EXPECT_EQ(cd["cells_left_out"], 1);  // cell 5 has no error bar
  EXPECT_EQ(cd["window"]["cells"], 39);
  EXPECT_EQ(cd["kappa_unit"], "mass/time");
  EXPECT_EQ(cd["ratio_unit"], "length^2");
  EXPECT_GE(int(cd["cells_fail"]), 30);  // kappa = 4 rho nu: Q = -rho nu dT/dx fails nearly everywhere
  EXPECT_TRUE(j["missing"].empty());
  // Every reported quantity has its flag. Here each rests on enough data: 14000 tail values
  // from 400 grains, 100 bootstrap replicates (the 100 a 90% percentile interval needs: 5
  // beyond each end), 39 cells whose input errors are flagged converged by the writer.
  for (const char* key : {"alpha", "alpha_density", "alpha_survival", "alpha_xmin", "path_alpha", "path_alpha_density",
                          "path_alpha_survival", "path_alpha_xmin", "kappa", "kappa_over_rho_fc"}) {
    ASSERT_TRUE(j.contains(std::string(key) + "_converged")) << key;
    EXPECT_EQ(j[std::string(key) + "_converged"], true) << key << ": " << j["convergence"].dump();
  }
  for (const char* key : {"alpha_p_value", "path_alpha_p_value", "alpha_paper_model", "alpha_paper_model_survival"})
    EXPECT_TRUE(j[std::string(key) + "_converged"].is_boolean()) << key;
  EXPECT_EQ(j["convergence"]["alpha"]["why"], "");
  // The table's closing line names what did not converge: at most the p-values (20 goodness-of-fit
  // replicates leave a p near 0.3 within 2 binomial sigma of 0.1), never alpha or kappa.
  const std::size_t at = r.out.find("\nconverged: ");
  ASSERT_NE(at, std::string::npos) << r.out;
  const std::string closing = r.out.substr(at + 1, r.out.find('\n', at + 1) - at - 1);
  for (const char* key : {" alpha,", " alpha ", "alpha_xmin", " path_alpha,", " path_alpha ", "kappa", "paper_model"})
    EXPECT_EQ(closing.find(key), std::string::npos) << closing;
}

// The converged flags say when an error cannot be used, and why: too few bootstrap
// replicates for a 90% percentile interval (20 < 100), input errors of the conductivity
// whose block averaging did not converge (the file's *_converged = 0), and a file that
// does not say (no *_converged arrays).
TEST_F(FitCli, ConvergedFlagsSayWhenAnErrorCannotBeUsed) {
  const std::string file = path("unconverged.h5"), out = path("fit.json");
  {
    Writer w(file);
    write_free_times(w, make_free_times(kSamples, 20261213), true);
    write_energy(w, 2, 0);
  }
  Result r = granular("fit '" + file + "' --json '" + out + "' --bootstrap 20 --gof 0 --threads 2");
  ASSERT_EQ(r.rc, 0) << r.err << r.out;  // the fits themselves converged
  json j = read_json(out);
  EXPECT_TRUE(j["alpha"].is_number());
  for (const char* key : {"alpha", "alpha_density", "alpha_survival", "alpha_xmin", "alpha_p_value", "path_alpha",
                          "alpha_paper_model", "kappa", "kappa_over_rho_fc"})
    EXPECT_EQ(j[std::string(key) + "_converged"], false) << key;
  EXPECT_NE(j["convergence"]["alpha"]["why"].get<std::string>().find(
                "20 successful bootstrap replicates, fewer than the 100"),
            std::string::npos)
      << j["convergence"].dump();
  EXPECT_NE(j["convergence"]["alpha_p_value"]["why"].get<std::string>().find("skipped (--gof 0)"), std::string::npos);
  // 39 cells fitted (40 less cell 5, without an error bar), every one flagged 0.
  EXPECT_NE(j["convergence"]["kappa"]["why"].get<std::string>().find("39 of 39 fitted cells"), std::string::npos)
      << j["convergence"].dump();
  EXPECT_NE(r.out.find("NOT CONVERGED: 39 of 39 fitted cells"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("converged: all but alpha"), std::string::npos) << r.out;
  EXPECT_EQ(j["fits_converged"], 4);  // the solver's count is unchanged

  // The same energy results without the flags: convergence unknown, so not converged.
  const std::string bare = path("noflags.h5");
  {
    Writer w(bare);
    write_energy(w, 2, -1);
  }
  r = granular("fit '" + bare + "' --json '" + out + "' --quick");
  ASSERT_EQ(r.rc, 0) << r.err << r.out;
  j = read_json(out);
  EXPECT_TRUE(j["kappa"].is_number());
  EXPECT_EQ(j["kappa_converged"], false);
  EXPECT_NE(j["convergence"]["kappa"]["why"].get<std::string>().find("convergence is unknown"), std::string::npos)
      << j["convergence"].dump();
  EXPECT_EQ(j["alpha_converged"], false);  // not fitted: no free-times
}

TEST_F(FitCli, SliceOptionAndWindow) {
  const std::string file = path("energy.h5"), out = path("fit.json");
  {
    Writer w(file);
    write_energy(w, 8);
  }
  const Result r = granular("fit '" + file + "' --json '" + out + "' --slice 55 --kappa-window=-15,15 --quick");
  ASSERT_EQ(r.rc, 0) << r.err << r.out;
  const json j = read_json(out);
  // Slice y = 50: kappa = rho nu = 0.75, the paper's relation holds.
  EXPECT_EQ(j["fits"]["conductivity"]["slice_y"], 50.0);
  EXPECT_NEAR(double(j["kappa"]), 0.75, 3.0 * double(j["kappa_sigma"]));
  EXPECT_NEAR(double(j["kappa_over_rho_fc"]), 1.0, 3.0 * double(j["kappa_over_rho_fc_sigma"]));
  const json& cd = j["fits"]["conductivity"];
  // x in [-15, 15]: cells x = -14.5 ... 14.5, less cell 5 (x = -14.5, no error bar).
  EXPECT_EQ(cd["window"]["x_lo"], -13.5);
  EXPECT_EQ(cd["window"]["x_hi"], 14.5);
  EXPECT_EQ(cd["window"]["cells"], 29);
  // |z| <= 2 has probability 0.954 per cell: of 29 tested cells, expect ~1.3 fails; 5 is > 3 sigma out.
  EXPECT_LE(int(cd["cells_fail"]), 5);
  EXPECT_GE(int(cd["cells_hold"]) + int(cd["cells_unresolved"]), 24);
  // The free-times estimator is absent: said, and its keys are null.
  EXPECT_TRUE(j["alpha"].is_null());
  EXPECT_TRUE(j["path_alpha"].is_null());
  EXPECT_TRUE(j["alpha_p_value"].is_null());
  ASSERT_EQ(j["missing"].size(), 1u);
  EXPECT_EQ(j["missing"][0], "free-times: not in " + file);
  EXPECT_NE(r.out.find("free-times: not in " + file), std::string::npos) << r.out;
}

TEST_F(FitCli, FallsBackToTheHistogram) {
  const std::string file = path("binned.h5"), out = path("fit.json");
  {
    Writer w(file);
    write_free_times(w, make_free_times(50000, 99), false);  // raw arrays empty
  }
  const Result r = granular("fit '" + file + "' --json '" + out + "' --bootstrap 50");
  ASSERT_EQ(r.rc, 0) << r.err << r.out;
  EXPECT_NE(r.out.find("fitted the histogram"), std::string::npos) << r.out;
  const json j = read_json(out);
  EXPECT_EQ(j["alpha_source"], "binned");
  // The binned likelihood's sigma is close to the continuous one (docs/fits.md):
  // within 4 sigma as in tests/fit_powerlaw_test.cpp (censored flights are not in the histogram).
  EXPECT_NEAR(double(j["alpha"]), 2.75, 4.0 * double(j["alpha_sigma"]));  // density exponent of the generator
  EXPECT_NEAR(double(j["alpha_survival"]), double(j["alpha"]) - 1.0, 1e-12);
  // x_min is an edge (10 per decade): the cut-off's edge 1 or the next, 1.259.
  EXPECT_GE(double(j["alpha_xmin"]), 0.99);
  EXPECT_LE(double(j["alpha_xmin"]), 1.26);
  EXPECT_TRUE(j["alpha_p_value"].is_null());  // no goodness of fit without raw values
  EXPECT_TRUE(j["fits"]["free_time"]["comparisons"].empty());
  EXPECT_TRUE(j["kappa"].is_null());
  EXPECT_EQ(j["missing"][0], "energy: not in " + file);
}

// A results file written by the library: `granular run` with the energy
// estimator on a short chute run (no free-times estimator in it). The fit
// must read the real layout; the numbers of so short a run are not checked.
TEST_F(FitCli, ReadsAResultsFileOfARun) {
  const std::string file = path("run.h5"), out = path("fit.json");
  const std::string chute = GRANULAR_SOURCE_DIR "/data/scenes/chute-w50-mu0.9-p0.5.toml";
  Result r = granular("run '" + chute +
                      "' --transient 1e5 --collisions 3e5 --estimators energy --set cells=25,75 "
                      "--set window=2 --set slices=100 --out '" +
                      file + "' --quiet");
  ASSERT_EQ(r.rc, 0) << r.err;
  r = granular("fit '" + file + "' --json '" + out + "' --quick");
  ASSERT_EQ(r.rc, 0) << r.err << r.out;
  const json j = read_json(out);
  EXPECT_EQ(j["fits"]["conductivity"]["slice_y"], 100.0);
  EXPECT_TRUE(j["kappa"].is_number()) << j["fits"]["conductivity"].dump();
  EXPECT_EQ(j["fits"]["conductivity"]["kappa_unit"], "mass/time");
  EXPECT_TRUE(j["alpha"].is_null());
  EXPECT_EQ(j["missing"][0], "free-times: not in " + file);
}

TEST_F(FitCli, RefusesBadInputWithOneLine) {
  // Missing file.
  Result r = granular("fit '" + path("nope.h5") + "'");
  EXPECT_EQ(r.rc, 2);
  EXPECT_EQ(lines(r.err), 1u) << r.err;
  EXPECT_NE(r.err.find("nope.h5: no such file"), std::string::npos) << r.err;
  // Not HDF5.
  { std::ofstream(path("text.h5")) << "not hdf5\n"; }
  r = granular("fit '" + path("text.h5") + "'");
  EXPECT_EQ(r.rc, 2);
  EXPECT_EQ(lines(r.err), 1u) << r.err;
  EXPECT_NE(r.err.find("text.h5: not an HDF5 file"), std::string::npos) << r.err;
  // HDF5 but not a results file.
  {
    Writer w(path("other.h5"), false);
    w.f64("/data", std::vector<double>{1.0});
  }
  r = granular("fit '" + path("other.h5") + "'");
  EXPECT_EQ(r.rc, 2);
  EXPECT_EQ(lines(r.err), 1u) << r.err;
  EXPECT_NE(r.err.find("other.h5: not a granular results file"), std::string::npos) << r.err;
  // A results file with neither estimator.
  {
    Writer w(path("stress.h5"));
    w.group("/estimators/stress/results");
    w.f64("/estimators/stress/results/x", std::vector<double>{0.5});
  }
  r = granular("fit '" + path("stress.h5") + "'");
  EXPECT_EQ(r.rc, 2);
  EXPECT_EQ(lines(r.err), 1u) << r.err;
  EXPECT_NE(r.err.find("stress.h5: holds neither free-times nor energy"), std::string::npos) << r.err;
  // An energy group without the slices it needs, and no free-times: nothing to fit.
  {
    Writer w(path("noslices.h5"));
    w.group("/estimators/energy/results");
    w.f64("/estimators/energy/results/x", std::vector<double>{0.5});
  }
  r = granular("fit '" + path("noslices.h5") + "'");
  EXPECT_EQ(r.rc, 2);
  EXPECT_EQ(lines(r.err), 1u) << r.err;
  EXPECT_NE(r.err.find("noslices.h5: nothing to fit"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("slice_heat_flux_collisional"), std::string::npos) << r.err;
  // Inconsistent free-times arrays name the dataset.
  {
    Writer w(path("bad.h5"));
    w.group("/estimators/free-times/state");
    w.f64("/estimators/free-times/state/raw_time", std::vector<double>{1.0, 2.0}, "time");
    w.i64("/estimators/free-times/state/raw_censored", std::vector<std::int64_t>{0, 3});
  }
  r = granular("fit '" + path("bad.h5") + "'");
  EXPECT_EQ(r.rc, 2);
  EXPECT_EQ(lines(r.err), 1u) << r.err;
  EXPECT_NE(r.err.find("raw_censored[1] = 3: must be 0 or 1"), std::string::npos) << r.err;
}

TEST_F(FitCli, RefusesBadOptions) {
  const std::string file = path("energy.h5");
  {
    Writer w(file);
    write_energy(w, 9);
  }
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"--level 1.5", "--level 1.5: must be in (0, 1)"},
      {"--bootstrap 1", "--bootstrap 1: use 0 (none) or at least 2"},
      {"--gof -3", "--gof"},
      {"--xmin-range 3,1", "--xmin-range 3,1: need LO < HI"},
      {"--xmin-range 3", "--xmin-range 3: must be LO,HI"},
      {"--kappa-window=a,b", "--kappa-window a,b: must be LO,HI"},
      {"--slice abc", "--slice"},
      {"--frobnicate", "frobnicate"},
  };
  for (const auto& [opt, expect] : cases) {
    const Result r = granular("fit '" + file + "' " + opt);
    EXPECT_EQ(r.rc, 2) << opt;
    EXPECT_EQ(lines(r.err), 1u) << opt << ": " << r.err;
    EXPECT_NE(r.err.find(expect), std::string::npos) << opt << ": " << r.err;
    EXPECT_EQ(r.err.rfind("granular fit: ", 0), 0u) << opt << ": " << r.err;
  }
}

}  // namespace
