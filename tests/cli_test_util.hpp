// Shared fixture of the tests that run the `granular` command end to end:
// a fresh temporary directory per test, and a shell runner that captures the
// exit code, stdout and stderr.
#pragma once

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace granular::test {

inline const std::string kTool = GRANULAR_BINARY_DIR "/tools/granular";

struct Result {
  int rc = -1;
  std::string out, err;
};

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Derive and pass a prefix naming the suite; dir_ is removed after the test.
class CliTest : public ::testing::Test {
 protected:
  explicit CliTest(std::string prefix) : prefix_(std::move(prefix)) {}
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / (prefix_ + "-" + std::to_string(getpid()) + "-" +
                                                     ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::string path(const std::string& n) const { return (dir_ / n).string(); }
  // Runs a shell command line, stdin from /dev/null.
  Result sh(const std::string& command) const {
    const std::string o = path("stdout.txt"), e = path("stderr.txt");
    const int status = std::system((command + " >'" + o + "' 2>'" + e + "' </dev/null").c_str());
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, slurp(o), slurp(e)};
  }
  // Runs `granular ARGS` with stdout and stderr captured separately (so
  // stderr is not a terminal and no progress line is printed).
  Result granular(const std::string& args) const { return sh("'" + kTool + "' " + args); }
  std::filesystem::path dir_;

 private:
  std::string prefix_;
};

}  // namespace granular::test
