// granular run — simulate a scene: optional transient, a measured part, a
// summary for people (stdout) and for programs (--summary JSON).
//
// The engine is driven in chunks of at most kChunk collisions so that a
// progress line can be shown; chunking does not change the trajectory (a run()
// stopped by its collision limit continues exactly where it stopped).
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "bounds.hpp"
#include "commands.hpp"
#include "granular/checkpoint.hpp"
#include "granular/compress.hpp"
#include "interrupt.hpp"
#include "progress.hpp"
#include "granular/engine.hpp"
#include "granular/scene.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/io/file_kind.hpp"
#include "granular/stream.hpp"
#include "granular/version.hpp"

namespace granular::cli {
namespace {

constexpr std::uint64_t kDefaultCollisions = 1'000'000;
constexpr std::uint64_t kChunk = 200'000;
constexpr std::uint64_t kEventChunk = 2'000'000;
constexpr double kInf = std::numeric_limits<double>::infinity();

const char* reason_name(StopReason reason) { return stop_reason_name(reason); }

// Resting grains (docs/physics.md "Grains at rest"): what the model did in
// the measured part, as summary keys (docs/cli.md).
void add_rest_summary(nlohmann::json& j, const Scene& used, const Engine& engine, const Counters& a, const Counters& b,
                      double dissipated) {
  j["rest"] = used.rest;
  if (!used.rest) return;
  const double removed = b.energy_removed_by_rest - a.energy_removed_by_rest;
  const double added = b.energy_added_by_rest - a.energy_added_by_rest;
  const double kept = b.energy_kept_by_rest - a.energy_kept_by_rest;
  j["grains_resting"] = engine.resting_grains();
  j["rest_sleeps"] = b.rest_sleeps - a.rest_sleeps;
  j["rest_wakes"] = b.rest_wakes - a.rest_wakes;
  j["rest_bounces"] = b.rest_bounces - a.rest_bounces;
  j["rest_elastic"] = b.rest_elastic - a.rest_elastic;
  j["rest_kicks"] = b.rest_kicks - a.rest_kicks;
  j["energy_removed_by_rest"] = removed;
  j["energy_added_by_rest"] = added;
  j["energy_kept_by_rest"] = kept;
  const double total = dissipated + removed + kept;
  j["energy_removed_by_rest_fraction"] = total > 0 ? nlohmann::json(removed / total) : nlohmann::json(nullptr);
  j["energy_kept_by_rest_fraction"] = total > 0 ? nlohmann::json(kept / total) : nlohmann::json(nullptr);
  j["rest_load_impulse"] = b.rest_load_impulse - a.rest_load_impulse;
}

template <typename Line>
void print_rest_summary(const nlohmann::json& j, const Line& line) {
  const auto pct = [&](const char* key) {
    return j[key].is_null() ? std::string("-") : format("%.3g%%", 100.0 * j[key].get<double>());
  };
  line("resting grains",
       format("%llu now; %llu sleeps, %llu wakes, %llu bounces off resting grains (%llu elastic "
              "by rest.v_elastic), %llu rebounds raised to rest.v_min",
              j["grains_resting"].get<unsigned long long>(), j["rest_sleeps"].get<unsigned long long>(),
              j["rest_wakes"].get<unsigned long long>(), j["rest_bounces"].get<unsigned long long>(),
              j["rest_elastic"].get<unsigned long long>(), j["rest_kicks"].get<unsigned long long>()));
  line("rest energy", format("removed by sleeping %.6g (%s of the dissipation), kept by rest.v_elastic %.6g (%s), "
                             "added by rest.v_min %.6g",
                             j["energy_removed_by_rest"].get<double>(), pct("energy_removed_by_rest_fraction").c_str(),
                             j["energy_kept_by_rest"].get<double>(), pct("energy_kept_by_rest_fraction").c_str(),
                             j["energy_added_by_rest"].get<double>()));
}

// The engine stopped because the run cannot go on as asked (exit codes 3, 4).
bool is_failure(StopReason reason) {
  return reason == StopReason::kCollapse || reason == StopReason::kStalled || reason == StopReason::kNoCollisions;
}

// What one phase (transient or measured part) did.
struct Phase {
  StopReason reason = StopReason::kCollisions;
  std::string message;       // the engine's report for kCollapse
  bool interrupted = false;  // stopped early by SIGINT / SIGTERM (interrupt.hpp)
  Counters before, after;
  double time_start = 0.0, time_end = 0.0;
  double cpu = 0.0, wall = 0.0;

  std::uint64_t collisions() const { return after.collisions - before.collisions; }
  std::uint64_t events() const { return after.events - before.events; }
};

// What ends a phase: the first of these reached (0 / infinity = no limit).
struct PhaseLimits {
  std::uint64_t collisions = 0;
  std::uint64_t events = 0;
  double duration = kInf;
  double cpu_seconds = kInf;
  double stall_ratio = RunLimits{}.stall_ratio;
  bool until_rest = false;
};

// Runs until the first limit is reached, or the engine stops the run
// (collapse, stall, no collisions, nothing left to happen).
Phase run_phase(Engine& engine, const PhaseLimits& target, Progress& progress) {
  Phase phase;
  phase.before = engine.counters();
  phase.time_start = engine.time();
  const double cpu0 = cpu_seconds();
  const double wall0 = wall_seconds();
  const double t_end = phase.time_start + target.duration;
  const std::uint64_t collisions = target.collisions, events = target.events;
  std::uint64_t done = 0, done_events = 0;
  while (true) {
    RunLimits limits;
    limits.collisions = collisions > 0 ? std::min(kChunk, collisions - done) : kChunk;
    // Chunks of events too, so a run that makes no collisions still returns.
    limits.events = events > 0 ? std::min(kEventChunk, events - done_events) : kEventChunk;
    // The no-collision guard only where a collision count is what ends the run.
    if (collisions == 0) limits.max_events_without_collision = 0;
    limits.stall_ratio = target.stall_ratio;
    limits.until_rest = target.until_rest;
    if (std::isfinite(target.duration)) {
      limits.duration = t_end - engine.time();
      if (!(limits.duration > 0.0)) {  // rounding left nothing to run (0 would mean no limit)
        phase.reason = StopReason::kTime;
        break;
      }
    }
    if (std::isfinite(target.cpu_seconds)) {
      limits.cpu_seconds = target.cpu_seconds - (cpu_seconds() - cpu0);
      if (!(limits.cpu_seconds > 0.0)) {
        phase.reason = StopReason::kCpuTime;
        break;
      }
    }
    const RunResult result = engine.run(limits);
    done += result.collisions;
    done_events += result.events;
    progress.update(static_cast<double>(done), engine.time() - phase.time_start, target.duration);
    phase.reason = result.reason;
    phase.message = result.message;
    if (result.reason != StopReason::kCollisions && result.reason != StopReason::kEvents) break;
    if (collisions > 0 && done >= collisions) break;
    if (stop_signal() != 0) {
      phase.interrupted = true;
      break;
    }
    if (events > 0 && done_events >= events) {
      phase.reason = StopReason::kEvents;
      break;
    }
    if (result.events == 0) break;  // nothing will ever happen again (the engine's message says so)
  }
  phase.cpu = cpu_seconds() - cpu0;
  phase.wall = wall_seconds() - wall0;
  phase.after = engine.counters();
  phase.time_end = engine.time();
  progress.clear();
  return phase;
}

// The stream's size before it is written: the bytes per event of its
// columns as stored without bit-packing or deflate (float64 / float32 reals,
// uint8 / uint32 codes: an upper bound; docs/format.md gives the measured
// sizes), times the events expected. A run ends at the first limit, so the
// smallest estimate counts; none when nothing bounds it.
constexpr double kRecordWarnBytes = 4e9;

double column_bytes(const std::string& name, bool float32) {
  if (name == "time") return 8.0;
  if (name == "kind" || name == "outcome" || name == "wall") return 1.0;
  if (name == "i" || name == "j") return 4.0;
  const double real = float32 ? 4.0 : 8.0;
  if (name == "distance" || name == "restitution" || name == "energy_lost") return real;
  return 2.0 * real;  // r1, r2, v1_before, v2_before, v1_after, v2_after, q
}

double bytes_per_event(const std::vector<std::string>& columns, bool float32) {
  double b = 0.0;
  for (const std::string& c : columns) b += column_bytes(c, float32);
  return b;
}

// Recorded rows per pair collision and per unit of simulated time, from what
// a phase did (pair, wall and sieve rows, and an injection row per escape).
struct RowRates {
  double per_collision = 1.0;  // at least the collision itself
  double per_time = 0.0;       // 0: unknown
};

RowRates row_rates(const Counters& before, const Counters& after, double duration) {
  RowRates r;
  const double pairs = static_cast<double>(after.collisions - before.collisions);
  const double rows = pairs + static_cast<double>(after.wall_collisions - before.wall_collisions) +
                      static_cast<double>(after.sieve_reflections - before.sieve_reflections) +
                      2.0 * static_cast<double>(after.sieve_escapes - before.sieve_escapes);
  if (pairs > 0) r.per_collision = rows / pairs;
  if (duration > 0) r.per_time = rows / duration;
  return r;
}

// Creates nothing; refuses early a path whose directory does not exist, so a
// long run does not end in a write error.
void check_writable(const std::string& path, const std::string& option) {
  if (path.empty()) return;
  const std::filesystem::path parent = std::filesystem::path(path).parent_path();
  if (!parent.empty() && !std::filesystem::is_directory(parent)) {
    throw UsageError(option + " " + path + ": directory " + parent.string() + " does not exist");
  }
}

double ratio(double num, double den) { return den > 0 ? num / den : 0.0; }

// The stop reason shown and stored: the engine's, or "interrupted".
std::string stop_name(const Phase& phase) { return phase.interrupted ? "interrupted" : reason_name(phase.reason); }

}  // namespace

CLI::App* add_run_command(CLI::App& app, RunOptions& o) {
  CLI::App* cmd = app.add_subcommand("run",
                                     "Simulate a scene and print a summary.\n"
                                     "Runs --transient collisions (discarded), then --collisions and/or --time\n"
                                     "(default: 1e6 collisions); the first limit reached ends the run.");
  o.command = cmd;
  cmd->add_option("SCENE", o.scene, "Scene file (TOML, see docs/scenes.md); optional with --resume");
  cmd->add_option("--collisions,-n", o.collisions,
                  "Pair collisions to measure (e.g. 1e6; default 1e6 unless --time is given)")
      ->type_name("COUNT")
      ->check(count_validator());
  cmd->add_option("--time,-t", o.time, "Simulated time to measure [time units of the scene]")
      ->type_name("T")
      ->check(finite_validator(false));
  cmd->add_option("--events", o.events, "Events of any kind to process at most in the measured part (e.g. 1e8)")
      ->type_name("COUNT")
      ->check(count_validator());
  cmd->add_option("--cpu-time", o.cpu_time,
                  "CPU seconds the measured part may use at most (checked every 65536 events)")
      ->type_name("S")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--stall-ratio", o.stall_ratio,
                  "Stop as stalled when the simulated time per collision falls below this fraction of its largest "
                  "earlier value (docs/physics.md); 0: never")
      ->type_name("R")
      ->default_val(RunLimits{}.stall_ratio)
      ->check(CLI::Range(0.0, 1.0));
  cmd->add_flag("--until-rest", o.until_rest,
                "Stop with stop reason at_rest (exit 0) as soon as every grain rests (needs rest.enabled = true; "
                "with no other limit the run goes on until then)");
  cmd->add_option("--transient", o.transient, "Collisions to run first and discard (reported separately)")
      ->type_name("COUNT")
      ->check(count_validator());
  cmd->add_option("--seed", o.seed, "Random seed (overrides the scene's seed)")
      ->type_name("S")
      ->check(seed_validator());
  cmd->add_option("--scene-set", o.scene_set,
                  "Set a scene key, e.g. collisions.mu=0.95 or collisions.collapse_model=tc (repeatable; validated as "
                  "in the file)")
      ->type_name("TABLE.KEY=VALUE")
      ->allow_extra_args(false)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  cmd->add_option("--summary", o.summary, "Also write the summary as JSON to FILE")->type_name("FILE");
  cmd->add_option("--checkpoint", o.checkpoint, "Write a checkpoint (HDF5) to FILE at the end")->type_name("FILE");
  cmd->add_option("--resume", o.resume,
                  "Continue from a checkpoint written by --checkpoint instead of the scene's initial state")
      ->type_name("FILE")
      ->check(CLI::Validator(CLI::ExistingFile).description(""));
  cmd->add_flag("--quiet,-q", o.quiet, "No progress line on stderr (see --progress-every)");
  cmd->add_option("--guard-warn", o.guard_warn,
                  "Warn when the collapse model made more than this fraction of the measured collisions elastic")
      ->type_name("FRACTION")
      ->default_val(0.05)
      ->check(CLI::Range(0.0, 1.0));
  // The event stream (docs/format.md).
  const char* group = "Event stream (of the measured part; docs/format.md)";
  cmd->add_option("--record", o.record, "Record every event of the measured part to FILE (HDF5 event stream)")
      ->type_name("FILE")
      ->group(group);
  cmd->add_option("--profile", o.profile,
                  "Columns to record: minimal (default: time, kind, i, j, outcome, about 12 bytes/event; replay "
                  "re-simulates the "
                  "rest bit for bit) or full (every column, about 150 bytes/event; replay reads them)")
      ->type_name("NAME")
      ->check(CLI::IsMember({"full", "minimal"}))
      ->group(group);
  cmd->add_option("--columns", o.columns, "Columns recorded on top of the profile's, e.g. r1,v1_after,q")
      ->type_name("NAME,...")
      ->delimiter(',')
      ->check(CLI::IsMember(granular::stream_columns()))
      ->group(group);
  cmd->add_option("--precision", o.precision, "Precision of the position/velocity/... columns (time stays float64)")
      ->type_name("float64|float32")
      ->check(CLI::IsMember({"float64", "float32"}))
      ->group(group);
  cmd->add_option(
         "--flush-every", o.flush_every,
         "Events between flushes to disk (a killed run keeps every event up to its last flush); 0: at the end only")
      ->type_name("COUNT")
      ->check(count_validator())
      ->group(group);
  cmd->add_option(
         "--compression", o.compression,
         "Deflate level 0-9 of the time and real columns (default 0: none; integer columns are always bit-packed)")
      ->type_name("LEVEL")
      ->check(CLI::Range(0, 9))
      ->group(group);
  cmd->add_flag("--no-checksum", o.no_checksum, "No Fletcher-32 checksums on the columns that are not deflated")
      ->group(group);
  cmd->add_option("--keyframe-every", o.keyframe_every,
                  "Events between stored engine states (replay starts from the nearest); 0: the initial state only")
      ->type_name("COUNT")
      ->check(count_validator())
      ->group(group);
  // Estimators run online on the measured part (docs/estimators.md).
  const char* est = "Estimators (online, on the measured part; docs/estimators.md)";
  cmd->add_option("--estimators,-e", o.estimators,
                  "Run these estimators (comma-separated; granular estimate --list names them) and write --out")
      ->type_name("NAME,...")
      ->group(est);
  cmd->add_option("--out,-o", o.out, "Results file of --estimators (HDF5, docs/format.md)")
      ->type_name("FILE")
      ->group(est);
  cmd->add_option("--set", o.set, "Estimator option KEY=VALUE, e.g. cells=25,150 window=5 slices=100 (repeatable)")
      ->type_name("KEY=VALUE")
      ->allow_extra_args(false)  // one KEY=VALUE per --set: a positional FILE after it stays a FILE
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll)
      ->group(est);
  cmd->add_option("--sample-interval", o.sample_interval,
                  "Schedule a sample of every grain every DT of simulated time (for estimators that use samples)")
      ->type_name("DT")
      ->check(finite_validator(true))
      ->group(est);
  return cmd;
}

namespace {

// The command in its steps, in order; the members are what one step hands to
// the next.
class RunCommand {
 public:
  explicit RunCommand(const RunOptions& options) : o(options) {}

  int execute() {
    read_options();
    open_engine();
    run_transient();
    attach_observers();
    run_measured();
    summarise();
    const nlohmann::json j = summary_json();
    print_summary(j);
    return write_outputs(j);
  }

 private:
  // The limits and the recording options, checked.
  void read_options() {
    seed_given = o.command->count("--seed") > 0;
    const bool time_given = o.command->count("--time") > 0;
    if (o.scene.empty() && o.resume.empty()) {
      throw UsageError("a SCENE file is required (or --resume CHECKPOINT)");
    }
    if (!o.scene_set.empty() && !o.resume.empty()) {
      throw UsageError("--scene-set cannot be used with --resume (the checkpoint holds the scene)");
    }
    if (seed_given && !o.resume.empty()) {
      throw UsageError("--seed cannot be used with --resume (the checkpoint holds the random state)");
    }
    if (time_given && !std::isfinite(o.time)) throw UsageError("--time must be finite");
    collisions = o.collisions.empty() ? 0 : parse_count(o.collisions, "--collisions");
    if (!o.collisions.empty() && collisions == 0) throw UsageError("--collisions must be > 0");
    const bool events_given = !o.events.empty();
    cpu_given = o.command->count("--cpu-time") > 0;
    events = events_given ? parse_count(o.events, "--events") : 0;
    if (events_given && events == 0) throw UsageError("--events must be > 0");
    if (cpu_given && !std::isfinite(o.cpu_time)) throw UsageError("--cpu-time must be finite");
    if (o.collisions.empty() && !time_given && !events_given && !cpu_given && !o.until_rest) {
      collisions = kDefaultCollisions;
    }
    duration = time_given ? o.time : kInf;
    transient = parse_count(o.transient, "--transient");
    check_writable(o.summary, "--summary");
    check_writable(o.checkpoint, "--checkpoint");
    check_writable(o.record, "--record");
    check_writable(o.out, "--out");
    if (!o.estimators.empty() && o.out.empty())
      throw UsageError("--estimators needs --out FILE (where the results go)");
    if (o.estimators.empty() && (!o.out.empty() || !o.set.empty())) {
      throw UsageError(std::string(o.out.empty() ? "--set" : "--out") + " needs --estimators NAME,...");
    }
    for (const char* option : {"--profile", "--columns", "--precision", "--flush-every", "--compression",
                               "--no-checksum", "--keyframe-every"}) {
      if (o.record.empty() && o.command->count(option) > 0)
        throw UsageError(std::string(option) + " needs --record FILE");
    }
    record_options.profile = o.profile == "minimal" ? StreamProfile::kMinimal : StreamProfile::kFull;
    record_options.columns = o.columns;
    record_options.precision = o.precision == "float32" ? StreamPrecision::kFloat32 : StreamPrecision::kFloat64;
    record_options.flush_every = parse_count(o.flush_every, "--flush-every");
    record_options.compression = o.compression;
    record_options.checksum = !o.no_checksum;
    record_options.keyframe_every = parse_count(o.keyframe_every, "--keyframe-every");
  }

  // The engine: the scene's initial state, or the checkpoint's.
  void open_engine() {
    std::optional<Scene> scene;
    if (!o.scene.empty()) {
      io::require_kind(o.scene, io::FileKind::kScene);  // a stream, checkpoint or results file: say so
      scene = set_scene_keys(load_scene(o.scene), o.scene_set);
      if (seed_given) scene->seed = o.seed;
    }
    engine_.emplace(o.resume.empty() ? Engine(*scene) : granular::read_checkpoint(o.resume));
    Engine& engine = *engine_;
    if (!o.resume.empty() && scene && engine.scene().text != scene->text) {
      throw UsageError(o.scene + " differs from the scene stored in " + o.resume +
                       " (a resumed run continues the checkpoint's scene: give --resume alone)");
    }
    const Scene& used = engine.scene();
    scene_label = o.resume.empty() ? o.scene : used.source;
    if (o.until_rest && !used.rest) {
      throw UsageError("--until-rest needs resting grains: " + used.source +
                       " has rest.enabled = false (set it, e.g. --scene-set rest.enabled=true)");
    }
    if ((collisions > 0 || transient > 0) && engine.grains() < 2) {
      throw UsageError(used.source + ": grains.count = " + std::to_string(engine.grains()) +
                       ": no pair collision can happen with fewer than 2 grains, so a collision count (--collisions, "
                       "--transient, or the default 1e6) can never be reached; give --time or --events instead");
    }
  }

  // The transient (discarded), after which SIGINT / SIGTERM stop the run.
  void run_transient() {
    Engine& engine = *engine_;
    // From here on SIGINT / SIGTERM stop the run at the next chunk and it ends
    // as if its limit had been reached (every output written).
    catch_stop_signals();
    progress_.emplace("granular run", o.quiet);
    Progress& progress = *progress_;
    warm.before = warm.after = engine.counters();
    warm.time_start = warm.time_end = engine.time();
    if (transient > 0) {
      progress.start("transient", static_cast<double>(transient), "collisions");
      warm = run_phase(engine, PhaseLimits{.collisions = transient, .stall_ratio = o.stall_ratio}, progress);
    }
  }

  // Estimators, the stream recorder and the sample interval.
  void attach_observers() {
    Engine& engine = *engine_;
    // Estimators observe the measured part only (built before it starts, so a
    // bad name or option is refused before any time is spent).
    if (!o.estimators.empty()) estimator_set = make_estimator_set(engine.scene(), o.estimators, o.set);
    // Estimators that use samples (diffusion, correlation) say how often; the
    // user's --sample-interval wins.
    sample_interval = o.sample_interval;
    if (sample_interval <= 0.0 && estimator_set) sample_interval = estimator_set->sample_interval();
    {
      // Windows and samples bounded by what the run can hold (bounds.hpp),
      // before the stream file is created.
      const double mean_v2 = engine.grains() > 0 ? 2.0 * engine.kinetic_energy() /
                                                       (static_cast<double>(engine.grains()) * engine.scene().mass)
                                                 : 0.0;
      check_time_resolutions(engine.scene(), speed_scale(engine.scene(), std::sqrt(mean_v2)), duration,
                             estimator_set.get(), sample_interval,
                             o.sample_interval > 0.0 ? "--sample-interval" : "sample_interval (of the estimators)");
    }
    // The stream records the measured part: the recorder stores the state the
    // engine is in now and every event from here on.
    if (!o.record.empty()) {
      record_warning = record_size_warning();
      if (!record_warning.empty()) std::fprintf(stderr, "granular run: warning: %s\n", record_warning.c_str());
      recorder.emplace(o.record, engine, record_options);
      engine.attach(&*recorder);
    }
    if (estimator_set) engine.attach(estimator_set.get());
    if (sample_interval > 0.0) engine.set_sample_interval(sample_interval);
  }

  // The size the recording will have: a warning ("" for none) when large.
  std::string record_size_warning() const {
    // The size this recording will have, warned about before it starts.
    std::vector<std::string> cols = profile_columns(record_options.profile);
    for (const std::string& c : o.columns) {
      if (std::find(cols.begin(), cols.end(), c) == cols.end()) cols.push_back(c);
    }
    const double bpe = bytes_per_event(cols, record_options.precision == StreamPrecision::kFloat32);
    const RowRates rates = row_rates(warm.before, warm.after, warm.time_end - warm.time_start);
    double expected = kInf;
    std::string from;
    if (events > 0) expected = static_cast<double>(events), from = "--events";
    if (collisions > 0 && static_cast<double>(collisions) * rates.per_collision < expected) {
      expected = static_cast<double>(collisions) * rates.per_collision;
      from = warm.collisions() > 0
                 ? format("the collisions x %.3g events per collision of the transient", rates.per_collision)
                 : std::string("the collisions (at least one event each)");
    }
    if (std::isfinite(duration) && rates.per_time > 0 && duration * rates.per_time < expected) {
      expected = duration * rates.per_time;
      from = format("--time x %.4g events per unit time of the transient", rates.per_time);
    }
    std::string warning;
    if (std::isfinite(expected) && expected * bpe > kRecordWarnBytes) {
      const bool minimal = record_options.profile == StreamProfile::kMinimal && o.columns.empty();
      const double minimal_bytes = expected * bytes_per_event(profile_columns(StreamProfile::kMinimal), false);
      warning = format(
          "--record %s: the stream will take about %.3g GB (%.3g events from %s, x %.0f bytes per "
          "event of the %s columns before bit-packing)",
          o.record.c_str(), expected * bpe / 1e9, expected, from.c_str(), bpe, o.profile.c_str());
      if (!minimal) {
        warning += format("; the minimal profile (exact replay by re-simulation) would take about %.3g GB",
                          minimal_bytes / 1e9);
      }
    }
    return warning;
  }

  // The measured part.
  void run_measured() {
    Engine& engine = *engine_;
    Progress& progress = *progress_;
    if (is_failure(warm.reason) || warm.interrupted) {
      run = warm;  // nothing measured
      run.before = run.after;
      run.time_start = run.time_end;
      run.cpu = run.wall = 0.0;
    } else {
      progress.start("run", static_cast<double>(collisions), "collisions");
      run = run_phase(engine,
                      PhaseLimits{.collisions = collisions,
                                  .events = events,
                                  .duration = duration,
                                  .cpu_seconds = cpu_given ? o.cpu_time : kInf,
                                  .stall_ratio = o.stall_ratio,
                                  .until_rest = o.until_rest},
                      progress);
    }
    if (recorder) {
      recorder->close();
      recorded = recorder->rows();
      std::error_code ec;
      record_bytes = std::filesystem::file_size(o.record, ec);
    }
    collapsed = is_failure(run.reason);
    if (collapsed) {
      std::fprintf(stderr, "granular run: %s%s\n", is_failure(warm.reason) ? "transient: " : "", run.message.c_str());
    }
  }

  // The measured part's totals.
  void summarise() {
    Engine& engine = *engine_;
    const Scene& used = engine.scene();
    n = engine.grains();
    const Snapshot snap = engine.snapshot();
    double vy = 0.0;
    for (const Vec2& v : snap.v) vy += v.y;
    mean_vy = n > 0 ? vy / static_cast<double>(n) : 0.0;
    ke = engine.kinetic_energy();
    ke_per_grain = n > 0 ? ke / static_cast<double>(n) : 0.0;
    collisions_done = run.collisions();
    reflections = run.after.sieve_reflections - run.before.sieve_reflections;
    escapes = run.after.sieve_escapes - run.before.sieve_escapes;
    walls = run.after.wall_collisions - run.before.wall_collisions;
    dissipated = run.after.energy_dissipated - run.before.energy_dissipated;
    rate = ratio(static_cast<double>(collisions_done), run.cpu);
    time_rate = ratio(run.time_end - run.time_start, run.cpu);
    eta = engine.packing_fraction();
    guard = guard_stats(used, run.before, run.after);
    guard_advice = guard_warning(used, guard, o.guard_warn);
  }

  nlohmann::json summary_json() {
    Engine& engine = *engine_;
    const Scene& used = engine.scene();
    nlohmann::json j;
    j["version"] = kVersion;
    j["scene"] = scene_label;
    j["scene_name"] = used.name;
    if (!o.resume.empty()) j["resumed_from"] = o.resume;
    j["scene_set"] = o.scene_set;
    j["grains"] = n;
    j["seed"] = used.seed;
    j["stop_reason"] = stop_name(run);
    if (collapsed) j["collapse_message"] = run.message;
    if (!run.message.empty()) j["stop_message"] = run.message;
    j["injection_waits"] = run.after.injection_waits - run.before.injection_waits;
    j["grains_waiting"] = engine.waiting_grains();
    j["transient_collisions"] = warm.collisions();
    j["transient_events"] = warm.events();
    j["transient_simulated_time"] = warm.time_end - warm.time_start;
    j["transient_cpu_seconds"] = warm.cpu;
    j["collisions"] = collisions_done;
    j["events"] = run.events();
    j["time_start"] = run.time_start;
    j["time_end"] = run.time_end;
    j["simulated_time"] = run.time_end - run.time_start;
    j["cpu_seconds"] = run.cpu;
    j["wall_seconds"] = run.wall;
    j["collisions_per_cpu_second"] = rate;
    j["simulated_time_per_cpu_second"] = time_rate;
    j["packing_fraction"] = eta;
    if (const CompressReport* c = engine.compress_report()) {  // init.kind = "compress" (docs/cli.md)
      j["init_packing_fraction"] = c->packing_fraction;
      j["init_reduced_pressure"] = c->reduced_pressure;
      j["init_reduced_pressure_err"] = c->reduced_pressure_err;
      j["init_events"] = c->events;
      j["init_cpu_seconds"] = c->cpu_seconds;
    }
    j["energy_dissipated"] = dissipated;
    j["collapse_model"] = collapse_model_name(used.collapse_model);
    j["mu"] = used.mu;
    j["elastic_by_model"] = guard.elastic_by_model;
    j["elastic_by_model_fraction"] =
        collisions_done > 0 ? nlohmann::json(guard.elastic_fraction) : nlohmann::json(nullptr);
    j["effective_mu"] = collisions_done > 0 ? nlohmann::json(guard.effective_mu) : nlohmann::json(nullptr);
    j["energy_kept_by_model"] = guard.energy_kept;
    j["energy_kept_by_model_fraction"] = guard.energy_kept_fraction;
    j["guard_warn"] = o.guard_warn;
    j["warnings"] = nlohmann::json::array();
    if (!guard_advice.empty()) j["warnings"].push_back(guard_advice);
    if (!record_warning.empty()) j["warnings"].push_back(record_warning);
    add_rest_summary(j, used, engine, run.before, run.after, dissipated);
    j["kinetic_energy"] = ke;
    j["kinetic_energy_per_grain"] = ke_per_grain;
    j["mean_vy"] = mean_vy;
    j["sieve_reflections"] = reflections;
    j["sieve_escapes"] = escapes;
    if (reflections + escapes > 0) {
      j["sieve_reflected_fraction"] = static_cast<double>(reflections) / static_cast<double>(reflections + escapes);
    } else {
      j["sieve_reflected_fraction"] = nullptr;
    }
    j["wall_collisions"] = walls;
    hash = format("%016llx", static_cast<unsigned long long>(engine.state_hash()));
    j["state_hash"] = hash;
    if (!o.checkpoint.empty()) j["checkpoint"] = o.checkpoint;
    if (estimator_set) {
      j["estimators"] = o.estimators;
      j["results"] = o.out;
    }
    if (recorder) {
      j["record"] = o.record;
      j["record_events"] = recorded;
      j["record_bytes"] = record_bytes;
      j["record_columns"] = recorder->columns();
    }
    return j;
  }

  // The summary for people (stdout).
  void print_summary(const nlohmann::json& j) const {
    const Engine& engine = *engine_;
    const Scene& used = engine.scene();
    const auto line = [](const char* key, const std::string& value) {
      std::printf("%-27s %s\n", (std::string(key) + ":").c_str(), value.c_str());
    };
    const auto u64 = [](std::uint64_t v) { return std::to_string(v); };
    line("scene", scene_label + (used.name.empty() ? "" : " (" + used.name + ")"));
    if (!o.resume.empty()) line("resumed from", o.resume);
    for (const std::string& a : o.scene_set) line("scene key set", a);
    line("grains", u64(n));
    line("seed", u64(used.seed));
    if (warm.collisions() > 0 || transient > 0) {
      line("transient",
           format("%llu collisions, %llu events, %.6g time, %.3f cpu s",
                  static_cast<unsigned long long>(warm.collisions()), static_cast<unsigned long long>(warm.events()),
                  warm.time_end - warm.time_start, warm.cpu));
    }
    line("stop reason", stop_name(run));
    if (!run.message.empty() && !collapsed) line("stop message", run.message);
    line("collisions", u64(collisions_done));
    line("events", u64(run.events()));
    line("simulated time",
         format("%.6g (from %.6g to %.6g)", run.time_end - run.time_start, run.time_start, run.time_end));
    line("cpu seconds", format("%.3f", run.cpu));
    line("wall seconds", format("%.3f", run.wall));
    line("collisions per cpu second", format("%.4g", rate));
    line("time per cpu second", format("%.4g", time_rate));
    line("packing fraction", format("%.4f", eta));
    if (const CompressReport* c = engine.compress_report()) {
      const std::string z = std::isfinite(c->reduced_pressure)
                                ? format("%.4g +- %.2g (last growth cycle, out of equilibrium)", c->reduced_pressure,
                                         c->reduced_pressure_err)
                                : std::string("not measured (under N events)");
      line("init (compress)",
           format("packing fraction %.4f, reduced pressure %s, %llu events, %.3f cpu s", c->packing_fraction, z.c_str(),
                  static_cast<unsigned long long>(c->events), c->cpu_seconds));
    }
    line("energy dissipated", format("%.6g", dissipated));
    if (used.collapse_model != CollapseModel::kNone) {
      line("collapse model",
           format("%s: %llu collisions made elastic (%.3g%%), effective mu %.5g (mu = %.5g), "
                  "%.3g%% of the dissipation removed",
                  collapse_model_name(used.collapse_model), static_cast<unsigned long long>(guard.elastic_by_model),
                  100.0 * guard.elastic_fraction, guard.effective_mu, used.mu, 100.0 * guard.energy_kept_fraction));
    }
    if (used.rest) print_rest_summary(j, line);
    line("kinetic energy per grain", format("%.6g", ke_per_grain));
    line("mean v_y", format("%.6g", mean_vy));
    line("wall collisions", u64(walls));
    line("sieve reflections", u64(reflections));
    line("sieve escapes", u64(escapes));
    if (used.has_injection()) {
      line("injection waits",
           format("%llu (grains waiting now: %zu)",
                  static_cast<unsigned long long>(run.after.injection_waits - run.before.injection_waits),
                  engine.waiting_grains()));
    }
    line("reflected fraction",
         reflections + escapes > 0
             ? format("%.4f", static_cast<double>(reflections) / static_cast<double>(reflections + escapes))
             : std::string("-"));
    line("state hash", hash);
    if (!o.checkpoint.empty()) line("checkpoint", o.checkpoint);
    if (estimator_set) line("results", o.out + " (" + o.estimators + ")");
    if (recorder) {
      line("record",
           format("%s (%llu events, %.1f bytes/event)", o.record.c_str(), static_cast<unsigned long long>(recorded),
                  recorded > 0 ? static_cast<double>(record_bytes) / static_cast<double>(recorded) : 0.0));
    }
    std::fflush(stdout);
    if (!guard_advice.empty()) {
      std::fprintf(stderr, "granular run: warning: %s (--guard-warn %g sets this threshold)\n", guard_advice.c_str(),
                   o.guard_warn);
    }
  }

  // The checkpoint, results and summary files; the exit code.
  int write_outputs(const nlohmann::json& j) {
    Engine& engine = *engine_;
    const Scene& used = engine.scene();
    if (!o.checkpoint.empty()) granular::write_checkpoint(engine, o.checkpoint);
    if (estimator_set) {
      std::string scene_set;
      for (const std::string& a : o.scene_set) scene_set += (scene_set.empty() ? "" : " ") + a;
      write_estimator_results(o.out, *estimator_set,
                              {{"tool", "granular run"},
                               {"scene", scene_label},
                               {"scene_set", scene_set},
                               {"seed", std::to_string(used.seed)},
                               {"transient_collisions", std::to_string(warm.collisions())},
                               {"collisions", std::to_string(run.collisions())},
                               {"time_start", estimators::format_number(run.time_start)},
                               {"time_end", estimators::format_number(run.time_end)},
                               {"simulated_time", estimators::format_number(run.time_end - run.time_start)},
                               {"cpu_seconds", estimators::format_number(run.cpu)},
                               {"stop_reason", stop_name(run)},
                               {"estimators", o.estimators}});
    }
    if (!o.summary.empty()) {
      replace_file(o.summary, j.dump(2) + "\n");
    }
    if (run.interrupted) {
      const int signal = stop_signal();
      std::fprintf(stderr, "granular run: interrupted by %s after %llu collisions%s; every output written\n",
                   signal == SIGINT    ? "SIGINT"
                   : signal == SIGTERM ? "SIGTERM"
                                       : "a signal",
                   static_cast<unsigned long long>(warm.interrupted ? warm.collisions() : run.collisions()),
                   warm.interrupted ? " of the transient (nothing measured)" : "");
      return exit_code_for_signal(signal);
    }
    if (run.reason == StopReason::kCollapse) return kExitCollapse;
    return collapsed ? kExitStalled : kExitOk;
  }

  const RunOptions& o;
  // the options
  bool seed_given = false, cpu_given = false;
  std::uint64_t collisions = 0, events = 0, transient = 0;
  double duration = kInf;
  RecorderOptions record_options;
  // the run
  std::optional<Engine> engine_;
  std::string scene_label;
  std::optional<Progress> progress_;
  Phase warm, run;
  std::unique_ptr<estimators::EstimatorSet> estimator_set;
  double sample_interval = 0;
  std::optional<Recorder> recorder;
  std::string record_warning;
  std::uint64_t recorded = 0, record_bytes = 0;
  bool collapsed = false;
  // the totals
  std::size_t n{};
  double mean_vy{};
  double ke{};
  double ke_per_grain{};
  std::uint64_t collisions_done{};
  std::uint64_t reflections{};
  std::uint64_t escapes{};
  std::uint64_t walls{};
  double dissipated{};
  double rate{};
  double time_rate{};
  double eta{};
  GuardStats guard{};
  std::string guard_advice{};
  std::string hash;
};

}  // namespace

int run_command(const RunOptions& o) { return RunCommand(o).execute(); }

}  // namespace granular::cli
