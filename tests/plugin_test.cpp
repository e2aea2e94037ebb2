// Plug-in estimators in the `granular` command (docs/estimators.md,
// "Plug-ins"): the example plug-in (examples/estimator_plugin, built here as
// the MODULE test_estimator_plugin) loaded by --plugin and by
// GRANULAR_PLUGIN_PATH; online run, offline estimate and merge agree; every
// bad plug-in is refused with one line naming the file and exit code 2.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "cli_test_util.hpp"
#include "granular/io/results.hpp"
#include "granular/estimators/named_array.hpp"

namespace {

namespace fs = std::filesystem;

using granular::test::kTool;
using granular::test::Result;
using granular::test::slurp;
const std::string kPlugin = GRANULAR_PLUGIN_FILE;
const std::string kNotAPlugin = GRANULAR_NOT_A_PLUGIN;  // a shared library registering no estimator
const std::string kChute = GRANULAR_SOURCE_DIR "/data/scenes/chute-w50-mu0.9-p0.5.toml";

class Plugin : public granular::test::CliTest {
 protected:
  Plugin() : CliTest("granular-plugin") {}
  Result granular(const std::string& args, const std::string& env = "env -u GRANULAR_PLUGIN_PATH") const {
    return sh(env + " '" + kTool + "' " + args);
  }
};

TEST_F(Plugin, ListRunEstimateMerge) {
  Result r = granular("estimate --list --plugin " + kPlugin);
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_NE(r.out.find("sieve-impact "), std::string::npos) << r.out;

  r = granular("run " + kChute + " --transient 3e5 --collisions 3e5 -q --plugin " + kPlugin +
               " --estimators sieve-impact --set window=0.1 --record " + path("run.h5") + " --out " + path("a.h5"));
  ASSERT_EQ(r.rc, 0) << r.err;
  r = granular("estimate " + path("run.h5") + " -q --plugin " + kPlugin +
               " --estimators sieve-impact --set window=0.1 --out " + path("b.h5"));
  ASSERT_EQ(r.rc, 0) << r.err;
  // Online and offline: the same sums, so the same results, bit for bit.
  using granular::io::read_arrays;
  const auto a = read_arrays(path("a.h5"), "/estimators/sieve-impact/results");
  const auto b = read_arrays(path("b.h5"), "/estimators/sieve-impact/results");
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].name, b[i].name);
    EXPECT_EQ(a[i].f64, b[i].f64) << a[i].name;
  }
  // The reflected fraction is the scene's p = 0.5 within its error (each
  // floor hit is a Bernoulli(0.5) draw); shown, and asserted at 4 sigma.
  const double f = granular::estimators::find_array(a, "reflected_fraction").f64.at(0);
  const double ef = granular::estimators::find_array(a, "reflected_fraction_err").f64.at(0);
  EXPECT_LT(std::abs(f - 0.5), 4 * ef) << f << " +- " << ef;

  // merge needs the plug-in: refused without it (the message says how), done
  // with the search path.
  r = granular("merge " + path("a.h5") + " " + path("b.h5") + " --out " + path("ab.h5"));
  EXPECT_EQ(r.rc, 1);  // a results file that cannot be read as it is (docs/cli.md, exit codes)
  EXPECT_NE(r.err.find("no estimator named sieve-impact"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("--plugin"), std::string::npos) << r.err;
  const std::string dir = fs::path(kPlugin).parent_path().string();
  r = granular("merge " + path("a.h5") + " " + path("b.h5") + " --out " + path("ab.h5"), "GRANULAR_PLUGIN_PATH=" + dir);
  ASSERT_EQ(r.rc, 0) << r.err;
  const auto ab = read_arrays(path("ab.h5"), "/estimators/sieve-impact/results");
  EXPECT_EQ(granular::estimators::find_array(ab, "reflected_fraction").f64.at(0), f);  // twice the same sums
}

TEST_F(Plugin, BadPluginsAreRefusedNamingTheFile) {
  std::ofstream(path("text.so")) << "not a library\n";
  fs::copy_file(kPlugin, path("copy.so"));
  fs::create_directories(path("dir"));
  const struct {
    std::string args, env, text;
  } cases[] = {
      {"--plugin " + path("nosuch.so"), "", path("nosuch.so") + ": no such plug-in file"},
      {"--plugin " + path("text.so"), "", path("text.so") + ": cannot load the plug-in"},
      {"--plugin " + kNotAPlugin, "", kNotAPlugin + ": registers no estimator"},
      {"--plugin " + kPlugin + " --plugin " + path("copy.so"), "",
       path("copy.so") + ": registers estimator sieve-impact, a name already registered"},
      {"--plugin " + path("dir"), "", "is a directory"},
      {"", "GRANULAR_PLUGIN_PATH=" + path("nowhere"),
       "GRANULAR_PLUGIN_PATH = " + path("nowhere") + ": " + path("nowhere") + ": no such file or directory"},
  };
  for (const auto& c : cases) {
    const Result r = granular("estimate --list " + c.args, c.env.empty() ? "env -u GRANULAR_PLUGIN_PATH" : c.env);
    EXPECT_EQ(r.rc, 2) << c.args << c.env;
    EXPECT_NE(r.err.find(c.text), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "one line: " << r.err;
  }
  // The same file twice (by two paths) is loaded once.
  const Result same = granular("estimate --list --plugin " + kPlugin + " --plugin " +
                               (fs::path(kPlugin).parent_path() / "." / fs::path(kPlugin).filename()).string());
  EXPECT_EQ(same.rc, 0) << same.err;
}

}  // namespace
