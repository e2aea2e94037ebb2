// The estimator commands end to end: `granular run --estimators`,
// `granular estimate` on a recorded stream, `granular merge`, `--list`, and
// the refusals with their exit codes (docs/cli.md, docs/estimators.md).
// Online and offline results files hold identical arrays; merged halves of a
// resumed run equal one run to rounding.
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

#include "estimator_test_util.hpp"
#include "granular/io/results.hpp"
#include "granular/estimators/estimators.hpp"

using namespace granular::io;  // NOLINT(google-build-using-namespace): results files

namespace {

using granular::test::kTool;
using granular::test::Result;
using granular::test::slurp;

using granular::estimators::test::expect_close_arrays;
using granular::estimators::test::expect_config_error;
using granular::estimators::test::expect_same_arrays;

namespace fs = std::filesystem;
using namespace granular::estimators;

const std::string kChute = GRANULAR_SOURCE_DIR "/data/scenes/chute-w50-mu0.9-p0.5.toml";
const std::string kOpts = "--set window=0.5 --set cells=25,75 --set slices=100";

class EstimatorCli : public granular::test::CliTest {
 protected:
  EstimatorCli() : CliTest("granular-estimator-cli") {}
};

TEST_F(EstimatorCli, ListNamesEveryEstimator) {
  const Result r = granular("estimate --list");
  ASSERT_EQ(r.rc, 0) << r.err;
  for (const char* n : {"profiles", "stress", "fabric", "energy"}) {
    EXPECT_NE(r.out.find(std::string(n) + " "), std::string::npos) << r.out;
  }
}

TEST_F(EstimatorCli, OnlineEqualsOfflineAndMergeEqualsOneRun) {
  // Online, with the stream of the same measured part recorded.
  Result r = granular("run " + kChute +
                      " --transient 3e5 --collisions 3e5 -q --estimators profiles,stress,fabric,energy " + kOpts +
                      " --out " + path("online.h5") + " --record " + path("run.h5") + " --summary " + path("run.json"));
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_NE(slurp(path("run.json")).find("\"results\""), std::string::npos);
  // Offline on the stream.
  r = granular("estimate " + path("run.h5") + " --estimators profiles,stress,fabric,energy " + kOpts + " --out " +
               path("offline.h5"));
  ASSERT_EQ(r.rc, 0) << r.err;
  for (const char* n : {"profiles", "stress", "fabric", "energy"}) {
    const std::string g = std::string("/estimators/") + n;
    expect_close_arrays(read_arrays(path("online.h5"), g + "/state"), read_arrays(path("offline.h5"), g + "/state"),
                        0.0, std::string("online vs offline state: ") + n);
    expect_close_arrays(read_arrays(path("online.h5"), g + "/results"), read_arrays(path("offline.h5"), g + "/results"),
                        0.0, std::string("online vs offline: ") + n);
  }
  // Two halves (the second resumed from a checkpoint of the first) merged
  // against the one run of the same measured collisions.
  r = granular("run " + kChute + " --transient 3e5 --collisions 1e5 -q --estimators stress,energy " + kOpts +
               " --out " + path("a.h5") + " --checkpoint " + path("a_end.h5"));
  ASSERT_EQ(r.rc, 0) << r.err;
  r = granular("run --resume " + path("a_end.h5") + " --collisions 2e5 -q --estimators stress,energy " + kOpts +
               " --out " + path("b.h5"));
  ASSERT_EQ(r.rc, 0) << r.err;
  r = granular("merge " + path("a.h5") + " " + path("b.h5") + " --out " + path("ab.h5"));
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_NE(r.out.find("merged:"), std::string::npos);
  r = granular("run " + kChute + " --transient 3e5 --collisions 3e5 -q --estimators stress,energy " + kOpts +
               " --out " + path("whole.h5"));
  ASSERT_EQ(r.rc, 0) << r.err;
  for (const char* n : {"stress", "energy"}) {
    const std::string g = std::string("/estimators/") + n + "/state";
    expect_close_arrays(read_arrays(path("ab.h5"), g), read_arrays(path("whole.h5"), g), 1e-12,
                        std::string("merged halves vs one run: ") + n);
  }
  // A merge of results with different estimators or options is refused.
  r = granular("merge " + path("a.h5") + " " + path("online.h5") + " --out " + path("bad.h5"));
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("granular merge: "), std::string::npos) << r.err;
}

// Each --set takes one KEY=VALUE: a positional argument after it is not
// swallowed as a second value.
TEST_F(EstimatorCli, SetBeforeThePositional) {
  const Result r =
      granular("run --set window=0.5 --set cells=5,10 " + kChute + " --collisions 1e4 -q -e stress -o " + path("s.h5"));
  ASSERT_EQ(r.rc, 0) << r.err;
  const ResultsFile f = read_results(path("s.h5"));
  ASSERT_EQ(f.estimators.size(), 1u);
  EXPECT_EQ(f.estimators[0]->grid().nx, 5);
  EXPECT_EQ(f.estimators[0]->config().window, 0.5);
}

TEST_F(EstimatorCli, BadInputIsRefusedWithExitCode2) {
  struct Case {
    std::string args, message;
  };
  const Case cases[] = {
      {"run " + kChute + " --estimators nosuch --out " + path("x.h5"), "no estimator named nosuch"},
      {"run " + kChute + " --estimators stress", "--estimators needs --out"},
      {"run " + kChute + " --out " + path("x.h5"), "--out needs --estimators"},
      {"run " + kChute + " --estimators stress --out " + path("x.h5") + " --set window=-1", "window = -1: must be > 0"},
      {"run " + kChute + " --estimators stress --out " + path("x.h5") + " --set bogus=1", "bogus = 1: unknown option"},
      {"run " + kChute + " --estimators stress --out " + path("x.h5") + " --set fabric.window=1",
       "fabric is not among --estimators"},
      {"run " + kChute + " --estimators stress --out " + path("x.h5") + " --set window", "must be KEY=VALUE"},
      {"estimate --out " + path("x.h5"), "a stream FILE is required"},
  };
  for (const Case& c : cases) {
    const Result r = granular(c.args);
    EXPECT_EQ(r.rc, 2) << c.args << "\n" << r.err;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.args << "\n" << r.err;
    EXPECT_FALSE(fs::exists(path("x.h5"))) << c.args;
  }
}

}  // namespace
