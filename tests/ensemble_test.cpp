// Ensembles and sweeps end to end (docs/scaling.md): `granular ensemble` in
// one process, on --jobs processes, and on 2 MPI ranks (when the build has
// MPI and mpirun exists) gives bit-identical merged results, equal to
// separate runs merged with `granular merge`; merged /run keeps the summed
// counts; the between-replica spread agrees with the block-averaging errors
// (chi-squared); a sweep completes, survives being killed and restarted, and
// its index and table are complete; --scene-set refuses what the file would.
#include <gtest/gtest.h>
#include <gsl/gsl_cdf.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>

#include "cli_test_util.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/io/results.hpp"

namespace {

namespace fs = std::filesystem;
using namespace granular::estimators;
using granular::io::read_arrays;
using granular::io::read_results;
using granular::io::ResultsFile;

using granular::test::kTool;
using granular::test::Result;
using granular::test::slurp;
const std::string kGas = GRANULAR_SOURCE_DIR "/data/scenes/periodic-elastic.toml";
// 200 elastic disks at area fraction 0.39; profiles on a 4 x 4 grid, windows
// of 2 time units: short replicas with many independent windows each.
const std::string kRun =
    "--transient 2e4 --collisions 1e5 --estimators profiles,stress --set cells=4,4 --set window=2 --set slices=20";

class Ensemble : public granular::test::CliTest {
 protected:
  Ensemble() : CliTest("granular-ensemble") {}
  Result granular(const std::string& args) const { return sh("'" + kTool + "' " + args); }
};

// Every dataset of every estimator's state and results, bit for bit.
void expect_same_results(const std::string& a, const std::string& b) {
  const ResultsFile fa = read_results(a), fb = read_results(b);
  ASSERT_EQ(fa.estimators.size(), fb.estimators.size());
  for (std::size_t e = 0; e < fa.estimators.size(); ++e) {
    const std::string name = fa.estimators[e]->name();
    for (const char* part : {"/state", "/results"}) {
      const auto xa = read_arrays(a, "/estimators/" + name + part), xb = read_arrays(b, "/estimators/" + name + part);
      ASSERT_EQ(xa.size(), xb.size()) << name << part;
      for (std::size_t k = 0; k < xa.size(); ++k) {
        SCOPED_TRACE(name + part + "/" + xa[k].name);
        EXPECT_EQ(xa[k].name, xb[k].name);
        EXPECT_EQ(xa[k].i64, xb[k].i64);
        ASSERT_EQ(xa[k].f64.size(), xb[k].f64.size());
        for (std::size_t i = 0; i < xa[k].f64.size(); ++i) {
          const double u = xa[k].f64[i], v = xb[k].f64[i];
          EXPECT_TRUE((std::isnan(u) && std::isnan(v)) || std::memcmp(&u, &v, sizeof u) == 0)
              << i << ": " << u << " vs " << v;
        }
      }
    }
  }
}

bool have_mpirun() {
  return std::system("command -v mpirun >/dev/null 2>&1") == 0 &&
         std::system(("'" + kTool + "' ensemble --help 2>/dev/null | grep -q 'this build has MPI'").c_str()) == 0;
}

TEST_F(Ensemble, OneProcessJobsMpiAndSeparateRunsMergeBitIdentically) {
  Result r = granular("ensemble " + kGas + " --replicas 3 --out " + path("one") + " " + kRun);
  ASSERT_EQ(r.rc, 0) << r.err << r.out;
  r = granular("ensemble " + kGas + " --replicas 3 --jobs 2 --out " + path("jobs") + " " + kRun);
  ASSERT_EQ(r.rc, 0) << r.err;
  expect_same_results(path("one/ensemble.h5"), path("jobs/ensemble.h5"));
  // The same replicas as separate runs (seed_r = seed + r * 2^32, the scene's seed 1).
  std::string files;
  for (int k = 0; k < 3; ++k) {
    const std::string seed = std::to_string(1ULL + (static_cast<unsigned long long>(k) << 32));
    r = granular("run " + kGas + " " + kRun + " --seed " + seed + " -q --out " +
                 path("sep" + std::to_string(k) + ".h5"));
    ASSERT_EQ(r.rc, 0) << r.err;
    files.append(1, ' ').append(path("sep" + std::to_string(k) + ".h5"));
  }
  r = granular("merge" + files + " --out " + path("merged.h5"));
  ASSERT_EQ(r.rc, 0) << r.err;
  expect_same_results(path("one/ensemble.h5"), path("merged.h5"));
  // Merged /run holds the summed counts and the inputs.
  const ResultsFile m = read_results(path("merged.h5"));
  EXPECT_EQ(m.run.at("collisions"), "300000");
  EXPECT_EQ(m.run.at("inputs"), "3");
  EXPECT_EQ(m.run.at("seeds"), "1,4294967297,8589934593");
  if (!have_mpirun()) {
    GTEST_SKIP() << "this build has no MPI or mpirun is missing: the 2-rank half is not run";
  }
  r = sh("mpirun --allow-run-as-root --oversubscribe -n 2 '" + kTool + "' ensemble " + kGas + " --replicas 3 --out " +
         path("mpi") + " " + kRun);
  ASSERT_EQ(r.rc, 0) << r.err << r.out;
  EXPECT_NE(r.out.find("2 ranks"), std::string::npos) << r.out;
  expect_same_results(path("one/ensemble.h5"), path("mpi/ensemble.h5"));
}

// The replicas' values x_rk (replica r, element k) and block errors s_rk of
// one result.
void replica_values(const std::string& dir, int R, const std::string& estimator, const std::string& name,
                    std::vector<std::vector<double>>& x, std::vector<std::vector<double>>& s) {
  x.assign(R, {});
  s.assign(R, {});
  for (int k = 0; k < R; ++k) {
    const std::string f = dir + "/replicas/r000" + std::to_string(k) + ".h5";
    const auto res = read_arrays(f, "/estimators/" + estimator + "/results");
    x[k] = find_array(res, name).f64;
    s[k] = find_array(res, name + "_err").f64;
  }
}

TEST_F(Ensemble, ReplicaSpreadAgreesWithBlockErrors) {
  // Reference (theory): if the block-averaging errors are right, replica
  // r's value x_rk of element k scatters about the replicas' mean with
  // variance s_rk^2 (its own block error), so
  // sum_k sum_r (x_rk - xbar_k)^2 / s_rk^2 follows chi^2 with K (R - 1)
  // degrees of freedom. Accepted between the 0.1% and 99.9% quantiles.
  // The box is small (20 x 20, 50 grains) so that its slowest density and
  // momentum modes relax within a few windows; in the shipped 40 x 40 gas
  // they do not, and the same test measures chi^2/dof = 1.32 (packing
  // fraction) and 2.36 (velocity): block errors too small, which only
  // replicas reveal (docs/scaling.md).
  const int R = 8;
  Result r = granular("ensemble " + kGas + " --replicas " + std::to_string(R) + " --jobs 2 --quiet --out " + path("e") +
                      " --transient 2e4 --collisions 2e5 --estimators profiles --set cells=2,2 --set window=2 "
                      "--set slices=10 --scene-set domain.width=20 --scene-set domain.height=20 "
                      "--scene-set grains.count=50");
  ASSERT_EQ(r.rc, 0) << r.err;
  const auto spread = read_arrays(path("e/ensemble.h5"), "/ensemble/profiles");
  for (const char* name : {"packing_fraction", "velocity"}) {
    SCOPED_TRACE(name);
    std::vector<std::vector<double>> x, s;
    replica_values(path("e"), R, "profiles", name, x, s);
    const auto& mean = find_array(spread, std::string(name) + "_replica_mean").f64;
    ASSERT_EQ(mean.size(), x[0].size());
    double chi2 = 0;
    std::size_t dof = 0;
    for (std::size_t e = 0; e < mean.size(); ++e) {
      for (int k = 0; k < R; ++k) {
        ASSERT_GT(s[k][e], 0.0);
        const double d = x[k][e] - mean[e];
        chi2 += d * d / (s[k][e] * s[k][e]);
      }
      dof += R - 1;
    }
    EXPECT_GT(chi2, gsl_cdf_chisq_Pinv(0.001, static_cast<double>(dof))) << "dof " << dof;
    EXPECT_LT(chi2, gsl_cdf_chisq_Pinv(0.999, static_cast<double>(dof))) << "dof " << dof;
  }
  // ensemble.json reports the comparison per result.
  const auto j = nlohmann::json::parse(slurp(path("e/ensemble.json")));
  EXPECT_TRUE(j["spread"].contains("profiles/packing_fraction"));
}

TEST_F(Ensemble, SpreadOfAConservedEnergyIsTheInitialDraws) {
  // An elastic gas keeps the kinetic energy it starts with, so block errors
  // within a replica see none of its replica-to-replica variance; the
  // spread must. Reference (theory): the initial velocities are Gaussian
  // with variance T0 per component, their mean removed, so with m = 1,
  // 2 E_r / T0 ~ chi^2(2N - 2): the box's kinetic energy density e_r = E_r / A
  // has variance T0^2 (2N - 2) / (2 A^2). Then sum_r (e_r - ebar)^2 / var
  // ~ chi^2(R - 1) (independent replicas: distinct seeds).
  const int R = 8;
  const double N = 200, A = 40.0 * 40.0, T0 = 1.0;
  Result r = granular("ensemble " + kGas + " --replicas " + std::to_string(R) + " --jobs 2 --quiet --out " + path("e") +
                      " --transient 1e4 --collisions 2e4 --estimators energy --set cells=1,1 --set window=2");
  ASSERT_EQ(r.rc, 0) << r.err;
  std::vector<std::vector<double>> x, s;
  replica_values(path("e"), R, "energy", "kinetic_energy_density", x, s);
  double mean = 0;
  for (int k = 0; k < R; ++k) mean += x[k][0] / R;
  double ss = 0;
  for (int k = 0; k < R; ++k) ss += (x[k][0] - mean) * (x[k][0] - mean);
  const double var = T0 * T0 * (2 * N - 2) / (2 * A * A);
  EXPECT_GT(ss / var, gsl_cdf_chisq_Pinv(0.001, R - 1.0));
  EXPECT_LT(ss / var, gsl_cdf_chisq_Pinv(0.999, R - 1.0));
  // The stored replica error is sd / sqrt(R) of those values (independent
  // calculation here).
  const auto spread = read_arrays(path("e/ensemble.h5"), "/ensemble/energy");
  const double stored = find_array(spread, "kinetic_energy_density_replica_err").f64.at(0);
  EXPECT_NEAR(stored, std::sqrt(ss / (R - 1)) / std::sqrt(static_cast<double>(R)), 1e-12 * stored);
  EXPECT_NEAR(find_array(spread, "kinetic_energy_density_replica_mean").f64.at(0), mean, 1e-12 * mean);
}

TEST_F(Ensemble, SceneSetIsRefusedLikeTheFile) {
  const Result a =
      granular("ensemble " + kGas + " --replicas 2 --out " + path("x") + " " + kRun + " --scene-set collisions.mu=1.5");
  const Result b = granular("run " + kGas + " --collisions 10 --scene-set collisions.mu=1.5");
  EXPECT_EQ(a.rc, 2);
  EXPECT_EQ(b.rc, 2);
  // The same message after the command's name.
  const auto tail = [](const std::string& e) { return e.substr(e.find(": ") + 2); };
  EXPECT_EQ(tail(a.err), tail(b.err));
  EXPECT_FALSE(fs::exists(path("x/replicas")));
}

TEST_F(Ensemble, SweepCompletesSurvivesAKillAndResumes) {
  {
    std::ofstream f(path("sweep.toml"));
    f << "scene = \"" << kGas << "\"\n"
      << "replicas = 2\n"
      << "[run]\ntransient = \"1e4\"\ncollisions = \"6e4\"\nestimators = \"profiles\"\n"
      << "set = [\"cells=2,2\", \"window=2\", \"slices=20\"]\n"
      << "[grid]\n\"grains.count\" = [150, 200]\n\"init.temperature\" = [1.0, 2.0]\n"
      << "[table]\nobservables = [\"profiles/temperature[0]\", \"profiles/packing_fraction[0]\"]\n"
      << "plot_x = \"init.temperature\"\n";
  }
  // Started, then killed (SIGKILL: no clean shutdown) once a replica is done.
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    setpgid(0, 0);
    execl(kTool.c_str(), kTool.c_str(), "sweep", path("sweep.toml").c_str(), "--out", path("sw").c_str(), "--no-plot",
          static_cast<char*>(nullptr));
    _exit(127);
  }
  setpgid(pid, pid);
  bool some = false;
  for (int i = 0; i < 600 && !some; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    some = fs::exists(path("sw/points/p0000/replicas/r0000.h5"));
  }
  kill(-pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(some) << "no replica finished before the kill";
  const std::string kept = slurp(path("sw/points/p0000/replicas/r0000.h5"));
  // Restarted: completes, keeping what was done.
  const Result r = granular("sweep " + path("sweep.toml") + " --out " + path("sw"));
  ASSERT_EQ(r.rc, 0) << r.err << r.out;
  EXPECT_EQ(slurp(path("sw/points/p0000/replicas/r0000.h5")), kept);
  const auto index = nlohmann::json::parse(slurp(path("sw/index.json")));
  ASSERT_EQ(index["points"].size(), 4u);
  EXPECT_EQ(index["complete"], 4);
  for (const auto& p : index["points"]) {
    EXPECT_EQ(p["status"], "done");
    EXPECT_TRUE(fs::exists(p["results"].get<std::string>()));
  }
  const auto table = nlohmann::json::parse(slurp(path("sw/table.json")));
  ASSERT_EQ(table.size(), 4u);
  for (const auto& row : table) {
    ASSERT_EQ(row["observables"].size(), 2u);
    for (const auto& ob : row["observables"]) {
      EXPECT_TRUE(ob["value"].is_number()) << ob.dump();
      EXPECT_TRUE(ob["error"].is_number()) << ob.dump();
      EXPECT_TRUE(ob["replica_error"].is_number()) << ob.dump();
    }
  }
  // The temperature follows the swept initial temperature. Reference
  // (theory): an elastic gas keeps its kinetic energy, so each replica's
  // temperature is the variance of its 2N Gaussian initial velocity
  // components, T0 (1 +- sqrt(1/N)); the mean of 2 replicas scatters by
  // T0 sqrt(1/(2N)) about T0, beside the block error of the windows.
  for (const auto& row : table) {
    const double t0 = std::stod(row["keys"]["init.temperature"].get<std::string>());
    const double n = std::stod(row["keys"]["grains.count"].get<std::string>());
    const auto& ob = row["observables"][0];
    const double draw = t0 * std::sqrt(1.0 / (2.0 * n)), err = ob["error"].get<double>();
    EXPECT_NEAR(ob["value"].get<double>(), t0, 5 * std::sqrt(draw * draw + err * err)) << row.dump();
  }
  EXPECT_TRUE(fs::exists(path("sw/sweep.png")));
  EXPECT_NE(slurp(path("sw/table.md")).find("profiles/temperature[0]"), std::string::npos);
  // Another sweep file into the same directory is refused.
  {
    std::ofstream f(path("other.toml"));
    f << slurp(path("sweep.toml")) << "\n# changed\n";
  }
  const Result o = granular("sweep " + path("other.toml") + " --out " + path("sw"));
  EXPECT_EQ(o.rc, 2);
  EXPECT_NE(o.err.find("holds another sweep"), std::string::npos) << o.err;
}

}  // namespace
