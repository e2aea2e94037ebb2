// Progress of a long step on stderr, for every subcommand (docs/cli.md,
// "Progress").
//
// On a terminal the line is rewritten in place (\r) twice a second. When
// stderr is not a terminal (a log file, a pipe, a batch or cluster job) one
// whole line is written every progress_every() seconds (default 30,
// `--progress-every S`, 0: none), so a log shows that a job is alive, how far
// it is, how fast it goes and when it should end:
//
//   granular run: run: 1.20M / 10.0M collisions (12.0%), 352k/s, t = 123 / 1000, elapsed 0:30, ETA 4:10
//   granular fit: step 2 of 5, the free-path power law: elapsed 1:02 (this step 0:20)
//
// A background thread writes the lines, so a step that is one long library
// call (a fit, a plot) is reported too; update() only stores the state.
// Nothing is written by a step shorter than the interval.
#pragma once

#include <CLI/CLI.hpp>

#include <condition_variable>
#include <cstdint>
#include <limits>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace granular::cli {

// The interval of the log lines [s]: --progress-every when given, else the
// environment variable GRANULAR_PROGRESS_EVERY, else 30; 0: no log lines.
double progress_every();
void set_progress_every(double seconds);
// Registers --progress-every S on a subcommand (main.cpp does it for all).
void add_progress_option(CLI::App* command);
// The option to hand to a granular child process (e.g. report -> fit), so it
// reports at the same interval: {"--progress-every", "S"}.
std::vector<std::string> progress_arguments();

// "1234567" -> "1.23M".
std::string short_count(double n);
// Seconds -> "m:ss" or "h:mm:ss" ("--:--" when unknown).
std::string clock_time(double seconds);

class Progress {
 public:
  // `who` prefixes every line ("granular run"); quiet: no line at all.
  Progress(std::string who, bool quiet);
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;
  ~Progress();

  // A new phase: a label, and what counts as done (total 0: unknown, no
  // ETA; an empty unit: a step without a count, only its elapsed time).
  void start(std::string phase, double total = 0.0, std::string unit = "");
  // The phase's total, when it is known only once the phase runs.
  void set_total(double total);
  // How much of the phase is done; `t` the simulated time reached and
  // `t_total` its target (infinity: none), which also bound the ETA.
  void update(double done, double t = std::numeric_limits<double>::quiet_NaN(),
              double t_total = std::numeric_limits<double>::infinity());
  // Ends the phase: removes the terminal line (a log keeps its lines).
  void clear();
  // The line that would be written now (for tests and the ticker).
  std::string line() const;

 private:
  void tick();
  std::string line_locked(double now) const;

  std::string who_;
  bool terminal_ = false;
  bool enabled_ = false;
  double interval_ = 0.0;
  double wall0_ = 0.0;  // the command's start
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  bool stop_ = false;
  bool active_ = false;  // inside a phase
  std::string phase_, unit_;
  double total_ = 0.0, done_ = 0.0;
  double t_ = std::numeric_limits<double>::quiet_NaN();
  double t_total_ = std::numeric_limits<double>::infinity();
  double phase0_ = 0.0;    // the phase's start
  std::size_t shown_ = 0;  // length of the terminal line on screen
  std::thread thread_;
};

}  // namespace granular::cli
