// granular command — declarations shared by main.cpp and the subcommands.
//
// Each subcommand lives in cmd_<name>.cpp and provides two functions:
//   add_<name>_command(app, options)  registers the subcommand, its options
//                                     and its --help text on the top-level app;
//   <name>_command(options)           does the work and returns the exit code.
// main.cpp parses the command line and calls the chosen one through guarded(),
// which turns every exception into one line on stderr and an exit code.
#pragma once

#include <CLI/CLI.hpp>

#include <cmath>
#include <cstdarg>
#include <cstdint>
#include <cstdio>
#include <ctime>
#include <limits>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "granular/atomic_file.hpp"
#include "granular/observer.hpp"
#include "granular/stream.hpp"

namespace granular {
struct Scene;
namespace estimators {
class EstimatorSet;
}
}  // namespace granular

namespace granular::cli {

// Exit codes of every subcommand (docs/cli.md).
enum ExitCode : int {
  kExitOk = 0,
  kExitFailure = 1,   // anything else (I/O error, internal error)
  kExitBadInput = 2,  // bad command line or bad scene
  kExitCollapse = 3,  // the engine detected inelastic collapse
  kExitStalled = 4,   // the run could not progress: stalled, or no pair collision for its collision limit
};

// Bad command-line input found after parsing (exit code 2).
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The engine stopped with StopReason::kCollapse where the command cannot go on
// (exit code 3); what() is the engine's report.
class CollapseError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// --- granular run --------------------------------------------------------------
struct RunOptions {
  std::string scene;                   // SCENE (optional with --resume)
  std::string collisions;              // --collisions COUNT ("" = not given)
  double time = 0.0;                   // --time T [time] (0 = not given)
  std::string events;                  // --events COUNT ("" = not given): events of the measured part
  double cpu_time = 0.0;               // --cpu-time S [s] (0 = not given): CPU seconds of the measured part
  double stall_ratio = 1e-4;           // --stall-ratio R: RunLimits::stall_ratio (0: no stall detection)
  bool until_rest = false;             // --until-rest: stop as at_rest when every grain rests (rest.enabled)
  std::string transient = "0";         // --transient COUNT
  std::uint64_t seed = 0;              // --seed (used only when given)
  std::vector<std::string> scene_set;  // --scene-set TABLE.KEY=VALUE (repeatable)
  std::string summary;                 // --summary FILE (JSON)
  std::string checkpoint;              // --checkpoint FILE (HDF5, written at the end)
  std::string resume;                  // --resume FILE
  bool quiet = false;                  // --quiet: no progress line
  double guard_warn = 0.05;  // --guard-warn F: warn when the collapse model made more than F of the collisions elastic
  // Event stream (granular::Recorder, docs/format.md) of the measured part.
  std::string record;                  // --record FILE
  std::string profile = "minimal";     // --profile minimal|full (minimal: 12 bytes/event, the safe default)
  std::vector<std::string> columns;    // --columns NAME,... (added to the profile's)
  std::string precision = "float64";   // --precision float64|float32
  std::string flush_every = "1e6";     // --flush-every COUNT
  int compression = 0;                 // --compression LEVEL (deflate of the time and real columns)
  bool no_checksum = false;            // --no-checksum
  std::string keyframe_every = "1e6";  // --keyframe-every COUNT
  // Estimators run online on the measured part (cmd_run.cpp, docs/estimators.md).
  std::string estimators;        // --estimators NAME,... ("" = none)
  std::string out;               // --out FILE (results, HDF5)
  std::vector<std::string> set;  // --set KEY=VALUE (estimator options)
  double sample_interval = 0.0;  // --sample-interval DT (0: no samples)
  CLI::App* command = nullptr;   // the subcommand (to ask which options were given)
};
CLI::App* add_run_command(CLI::App& app, RunOptions& options);
int run_command(const RunOptions& options);

// --- granular bench ------------------------------------------------------------
struct BenchOptions {
  bool json = false;               // --json: one JSON object per line per case
  bool quick = false;              // --quick: small cases only, shorter timing
  std::vector<std::string> cases;  // --case NAME (repeatable; empty = all)
  double min_time = 0.0;           // --min-time SECONDS (0 = default: 2, quick 0.5)
  bool list = false;               // --list: print the case names and exit
  bool streams = false;            // --streams: the event-stream benchmark instead
  std::string stream_dir;          // --stream-dir DIR: where its files go (default: a temporary directory)
  std::string compare;             // --compare FILE: a saved --json run; print each case's rate over it
};
CLI::App* add_bench_command(CLI::App& app, BenchOptions& options);
int bench_command(const BenchOptions& options);

// --- granular info ---------------------------------------------------------------
struct InfoOptions {
  std::string stream;     // FILE
  bool json = false;      // --json
  bool no_check = false;  // --no-check: skip reading every row
};
CLI::App* add_info_command(CLI::App& app, InfoOptions& options);
int info_command(const InfoOptions& options);

// --- granular replay, and the entry point that runs observers on a stream -----------
// add_replay_options registers FILE and the range / mode options on any
// subcommand (granular replay, granular estimate); replay_stream opens the
// stream, replays it into the observers with a progress line on stderr (when
// it is a terminal and not quiet) and returns what was replayed. Errors throw
// granular::StreamError (one line, exit code 1).
struct ReplayCliOptions {
  std::string stream;                     // FILE
  std::string from_event, to_event;       // --from-event / --to-event COUNT ("" = not given)
  double from_time = 0.0, to_time = 0.0;  // --from-time / --to-time T (used when given)
  std::string mode = "auto";              // --mode auto|columns|resimulate
  double sample_interval = 0.0;           // --sample-interval DT (0: none)
  bool up_to_last_valid = false;          // --up-to-last-valid
  bool no_verify = false;                 // --no-verify: skip checksum verification
  bool quiet = false;                     // --quiet
  CLI::App* command = nullptr;
};
void add_replay_options(CLI::App* command, ReplayCliOptions& options);
granular::ReplayResult replay_stream(const ReplayCliOptions& options, const std::vector<granular::Observer*>& observers,
                                     const std::string& label);

struct ReplayCommandOptions {
  ReplayCliOptions replay;
  std::string summary;  // --summary FILE (JSON)
};
CLI::App* add_replay_command(CLI::App& app, ReplayCommandOptions& options);
int replay_command(const ReplayCommandOptions& options);

// --- granular estimate, granular merge (cmd_estimate.cpp, cmd_merge.cpp) ------------
struct EstimateOptions {
  ReplayCliOptions replay;       // FILE and the range / mode / sample options
  std::string estimators;        // --estimators NAME,... (default: every registered one)
  std::string out;               // --out FILE
  std::vector<std::string> set;  // --set KEY=VALUE
  bool list = false;             // --list: name every estimator and exit
};
CLI::App* add_estimate_command(CLI::App& app, EstimateOptions& options);
int estimate_command(const EstimateOptions& options);

// Shared by run and estimate: the estimators named in `list` (comma
// separated) built for `scene` with the --set KEY=VALUE options, in one set;
// results written to `out` with what the tool knows about the run. Bad names
// or options throw UsageError.
std::unique_ptr<granular::estimators::EstimatorSet> make_estimator_set(const granular::Scene& scene,
                                                                       const std::string& list,
                                                                       const std::vector<std::string>& set);
void write_estimator_results(const std::string& out, const granular::estimators::EstimatorSet& set,
                             const std::map<std::string, std::string>& run);

// Plug-in estimators (granular/estimators/plugin.hpp): --plugin FILE.so
// (repeatable) on every command that builds estimators by name; loading
// also takes every library on GRANULAR_PLUGIN_PATH. A bad plug-in throws
// UsageError naming the file.
void add_plugin_option(CLI::App* command, std::vector<std::string>& plugins);
void load_estimator_plugins(const std::vector<std::string>& plugins);
// Sets run["plugins"] to the loaded plug-ins' paths (':'-separated), if any:
// a merge or plan of the results file needs them again.
void record_plugins(std::map<std::string, std::string>& run);

struct MergeOptions {
  std::vector<std::string> inputs;  // FILE FILE ...
  std::string out;                  // --out FILE
};
CLI::App* add_merge_command(CLI::App& app, MergeOptions& options);
int merge_command(const MergeOptions& options);

// --- granular fit (cmd_fit.cpp): power laws and conductivity from a results file ----
struct FitOptions;
CLI::App* add_fit_command(CLI::App& app, std::shared_ptr<FitOptions>& options);
int fit_command(const FitOptions& options);

// --- granular report (cmd_report.cpp): the paper's figures and table -------------
struct ReportOptions;
CLI::App* add_report_command(CLI::App& app, std::shared_ptr<ReportOptions>& options);
int report_command(const ReportOptions& options);

// --- granular tradeoff (cmd_tradeoff.cpp): the speed-accuracy trade, measured -----
struct TradeoffOptions;
CLI::App* add_tradeoff_command(CLI::App& app, std::shared_ptr<TradeoffOptions>& options);
int tradeoff_command(const TradeoffOptions& options);
// --- granular plan (cmd_plan.cpp): how long to run for a target error -------------
struct PlanOptions;
CLI::App* add_plan_command(CLI::App& app, std::shared_ptr<PlanOptions>& options);
int plan_command(const PlanOptions& options);

// --- granular ensemble / granular sweep (cmd_ensemble.cpp) -------------------------
struct EnsembleOptions;
CLI::App* add_ensemble_command(CLI::App& app, std::shared_ptr<EnsembleOptions>& options);
int ensemble_command(const EnsembleOptions& options);
struct SweepOptions;
CLI::App* add_sweep_command(CLI::App& app, std::shared_ptr<SweepOptions>& options);
int sweep_command(const SweepOptions& options);

// --- helpers -------------------------------------------------------------------

// Runs args[0] (a path) with the arguments, waits, and returns its exit
// status (127: it could not be started); stdout and stderr go to `log` when
// it is not empty (process.cpp).
int spawn_process(const std::vector<std::string>& args, const std::string& log = "");
// The same in two steps: start_process returns the child's pid;
// wait_process(pid) its exit code (128 + signal when killed);
// wait_any_process(code) waits for any child, returns its pid, sets its code.
int start_process(const std::vector<std::string>& args, const std::string& log = "");
int wait_process(int pid);
int wait_any_process(int& code);
// <prefix>/share/granular/NAME beside the installed command, else
// SOURCE_TREE_DIR/NAME (a build tree); throws naming where it looked.
std::string find_installed_file(const std::string& name, const std::string& source_tree_dir);

// CPU time of the whole process (user + system) [s].
inline double cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// Monotonic wall-clock time [s].
inline double wall_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// printf into a std::string.
[[gnu::format(printf, 1, 2)]] inline std::string format(const char* fmt, ...) {
  va_list args;
  va_start(args, fmt);
  va_list copy;
  va_copy(copy, args);
  const int n = std::vsnprintf(nullptr, 0, fmt, copy);
  va_end(copy);
  std::string out(n > 0 ? static_cast<std::size_t>(n) : 0, '\0');
  if (n > 0) std::vsnprintf(out.data(), out.size() + 1, fmt, args);
  va_end(args);
  return out;
}

// Parses a count such as "200000", "1e6" or "2.5e5" (a non-negative integer,
// possibly written in scientific notation). Throws UsageError naming `what`.
inline std::uint64_t parse_count(const std::string& text, const std::string& what) {
  std::size_t used = 0;
  double value = 0.0;
  bool ok = !text.empty() && text.find_first_of("+-") == std::string::npos;
  if (ok) {
    try {
      value = std::stod(text, &used);
    } catch (const std::exception&) {
      ok = false;
    }
  }
  ok = ok && used == text.size() && value >= 0.0 && value <= 9.0e15 &&
       value == static_cast<double>(static_cast<std::uint64_t>(value));
  if (!ok) throw UsageError(what + " = " + text + ": must be a non-negative integer count (e.g. 200000 or 1e6)");
  return static_cast<std::uint64_t>(value);
}

// CLI11 check for options that take a count (same rules as parse_count).
inline CLI::Validator count_validator() {
  return CLI::Validator(
      [](std::string& text) -> std::string {
        try {
          parse_count(text, "value");
        } catch (const UsageError&) {
          return "must be a non-negative integer count (e.g. 200000 or 1e6), not " + text;
        }
        return {};
      },
      "");  // the option's type name says COUNT
}

// CLI11 check for a seed: a decimal integer in [0, 2^63 - 1], the range of
// scene.seed; anything else (a sign, a fraction, hex, a larger value) is
// refused, never wrapped or saturated.
inline CLI::Validator seed_validator() {
  return CLI::Validator(
      [](std::string& text) -> std::string {
        const std::string bad = "must be an integer in [0, 9223372036854775807] (as scene.seed), not " + text;
        if (text.empty() || text.size() > 19 || text.find_first_not_of("0123456789") != std::string::npos) return bad;
        if (text.size() == 19 && text > "9223372036854775807") return bad;
        return {};
      },
      "");
}

// CLI11 check for a finite number > 0 (or >= 0 with zero_ok), with a short
// message (CLI11's own ranges print the largest double in full).
inline CLI::Validator finite_validator(bool zero_ok) {
  return CLI::Validator(
      [zero_ok](std::string& text) -> std::string {
        const std::string bad = std::string("must be a finite number ") + (zero_ok ? ">= 0" : "> 0") + ", not " + text;
        std::size_t used = 0;
        double v = 0.0;
        try {
          v = std::stod(text, &used);
        } catch (const std::exception&) {
          return bad;
        }
        if (used != text.size() || !std::isfinite(v) || v < 0.0 || (!zero_ok && v == 0.0)) return bad;
        return {};
      },
      "");
}

}  // namespace granular::cli
