// granular replay — replay an event stream through observers.
//
// replay_stream() is the entry point every offline tool uses (granular
// estimate runs its estimators through it): it opens the stream, resolves the
// range and mode options, replays with a progress line on stderr, and reports
// a stream that is incomplete or was cut at a corrupt event. The `replay`
// subcommand itself runs one observer that summarises what it receives:
// counts per kind, energy dissipated, samples, and a digest of every record's
// bytes (equal digests: identical event sequences, e.g. a replay from the
// columns and one by re-simulation).
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bounds.hpp"
#include "commands.hpp"
#include "progress.hpp"
#include "granular/stream.hpp"

namespace granular::cli {
namespace {

// Counts, energy and a digest of everything delivered.
class Summary final : public Observer {
 public:
  explicit Summary(double mass) : mass_(mass) {}
  std::uint32_t wants() const override { return kAllEvents; }
  void on_pair(const PairCollision& e) override {
    ++pairs;
    energy += e.energy_lost;
    mix(e.time);
    mix(e.i);
    mix(e.j);
    mix(e.r1);
    mix(e.r2);
    mix(e.v1_before);
    mix(e.v2_before);
    mix(e.v1_after);
    mix(e.v2_after);
    mix(e.q);
    mix(e.distance);
    mix(e.restitution);
    mix(e.energy_lost);
  }
  void on_wall(const WallCollision& e) override {
    ++walls;
    energy += 0.5 * mass_ *
              (e.v_before.x * e.v_before.x + e.v_before.y * e.v_before.y - e.v_after.x * e.v_after.x -
               e.v_after.y * e.v_after.y);
    mix(e.time);
    mix(e.id);
    mix(static_cast<std::uint32_t>(e.wall));
    mix(e.r);
    mix(e.v_before);
    mix(e.v_after);
    mix(e.restitution_t);
  }
  void on_sieve(const SieveEvent& e) override {
    ++(e.outcome == SieveOutcome::kReflected ? reflections : escapes);
    mix(e.time);
    mix(e.id);
    mix(static_cast<std::uint32_t>(e.outcome));
    mix(e.r);
    mix(e.v_before);
    mix(e.v_after);
  }
  void on_injection(const Injection& e) override {
    ++injections;
    mix(e.time);
    mix(e.id);
    mix(e.r);
    mix(e.v);
    mix(e.radius);
    mix(e.mass);
    mix(e.attempts);
  }
  void on_rest(const RestChange& e) override {
    ++rest_changes;
    mix(e.time);
    mix(e.id);
    mix(e.r);
    mix(e.v_before);
    mix(static_cast<std::uint32_t>(e.asleep ? 1 : 0));
  }
  void on_sample(const Sample& s) override {
    ++samples;
    double ke = 0;
    for (std::size_t k = 0; k < s.v.size(); ++k) ke += 0.5 * s.mass[k] * norm2(s.v[k]);
    last_sample_ke = s.v.empty() ? 0.0 : ke / static_cast<double>(s.v.size());
  }

  std::uint64_t pairs = 0, walls = 0, reflections = 0, escapes = 0, injections = 0, rest_changes = 0, samples = 0;
  double energy = 0.0, last_sample_ke = 0.0;
  std::uint64_t digest = 1469598103934665603ULL;

 private:
  void bytes(const void* p, std::size_t n) {
    const auto* b = static_cast<const unsigned char*>(p);
    for (std::size_t k = 0; k < n; ++k) {
      digest ^= b[k];
      digest *= 1099511628211ULL;
    }
  }
  void mix(double v) { bytes(&v, sizeof v); }
  void mix(std::uint32_t v) { bytes(&v, sizeof v); }
  void mix(Vec2 v) {
    mix(v.x);
    mix(v.y);
  }
  double mass_;
};

}  // namespace

void add_replay_options(CLI::App* cmd, ReplayCliOptions& o) {
  o.command = cmd;
  cmd->add_option("FILE", o.stream, "Event stream (HDF5, written by granular run --record)")->required();
  cmd->add_option("--from-event", o.from_event, "First event (row number, from 0)")
      ->type_name("COUNT")
      ->check(count_validator());
  cmd->add_option("--to-event", o.to_event, "Stop before this event")->type_name("COUNT")->check(count_validator());
  cmd->add_option("--from-time", o.from_time, "Start at this simulated time (first event with time >= T)")
      ->type_name("T");
  cmd->add_option("--to-time", o.to_time, "Stop at this simulated time (last event with time <= T)")->type_name("T");
  cmd->add_option("--mode", o.mode,
                  "auto (columns when every column is float64, else resimulate), columns (build records from the\n"
                  "stored columns), resimulate (re-run the engine from the stored state, checking every event)")
      ->type_name("MODE")
      ->check(CLI::IsMember({"auto", "columns", "resimulate"}));
  cmd->add_option("--sample-interval", o.sample_interval, "Deliver a sample every DT of simulated time (0: none)")
      ->type_name("DT")
      ->check(finite_validator(true));
  cmd->add_flag("--up-to-last-valid", o.up_to_last_valid,
                "On a corrupt event, stop there and report (instead of failing)");
  cmd->add_flag("--no-verify", o.no_verify, "Do not verify chunk checksums while reading (faster)");
  cmd->add_flag("--quiet,-q", o.quiet, "No progress line on stderr");
}

ReplayResult replay_stream(const ReplayCliOptions& o, const std::vector<Observer*>& observers,
                           const std::string& label) {
  ReplayOptions ro;
  if (!o.from_event.empty()) ro.range.from_event = parse_count(o.from_event, "--from-event");
  if (!o.to_event.empty()) ro.range.to_event = parse_count(o.to_event, "--to-event");
  if (o.command != nullptr && o.command->count("--from-time") > 0) {
    if (!std::isfinite(o.from_time)) throw UsageError("--from-time must be finite");
    ro.range.from_time = o.from_time;
  }
  if (o.command != nullptr && o.command->count("--to-time") > 0) {
    if (!std::isfinite(o.to_time)) throw UsageError("--to-time must be finite");
    ro.range.to_time = o.to_time;
  }
  // An empty or reversed range is a mistake, not a request for nothing.
  if (!o.from_event.empty() && !o.to_event.empty() && ro.range.from_event >= ro.range.to_event) {
    throw UsageError("--from-event " + o.from_event + " must be before --to-event " + o.to_event +
                     " (the range is [from, to): it selects no event)");
  }
  if (o.command != nullptr && o.command->count("--from-time") > 0 && o.command->count("--to-time") > 0 &&
      !(o.from_time < o.to_time)) {
    throw UsageError(
        format("--from-time %g must be before --to-time %g (the range selects no event)", o.from_time, o.to_time));
  }
  ro.mode = o.mode == "columns"      ? ReplayMode::kColumns
            : o.mode == "resimulate" ? ReplayMode::kResimulate
                                     : ReplayMode::kAuto;
  ro.sample_interval = o.sample_interval;
  ro.up_to_last_valid = o.up_to_last_valid;
  ro.verify_checksums = !o.no_verify;

  StreamReader stream(o.stream);
  {
    // Samples are bounded by the stream's time span (bounds.hpp).
    const StreamInfo& info = stream.info();
    const double rms = std::sqrt(2.0 * info.scene.init_temperature);
    check_time_resolutions(info.scene, speed_scale(info.scene, rms), info.time_end - info.time_start, nullptr,
                           o.sample_interval, "--sample-interval");
  }
  Progress progress(label, o.quiet);
  progress.start("replay", static_cast<double>(stream.info().events), "events");
  ro.progress = [&](const ReplayProgress& p) {
    if (p.events_total > 0) progress.set_total(static_cast<double>(p.events_total));
    progress.update(static_cast<double>(p.events_done), p.time);
  };
  const ReplayResult r = stream.replay(observers, ro);
  progress.clear();
  if (!r.stream_complete) {
    std::fprintf(stderr,
                 "%s: note: %s is incomplete (its writer was killed or is still running): replayed the events up to "
                 "its last flush\n",
                 label.c_str(), o.stream.c_str());
  }
  if (r.stopped_early) std::fprintf(stderr, "%s: warning: %s\n", label.c_str(), r.warning.c_str());
  return r;
}

CLI::App* add_replay_command(CLI::App& app, ReplayCommandOptions& o) {
  CLI::App* cmd =
      app.add_subcommand("replay",
                         "Replay an event stream through the observer interface and summarise what was delivered:\n"
                         "counts per kind, energy dissipated, samples and a digest of every record (equal digests:\n"
                         "identical event sequences).");
  add_replay_options(cmd, o.replay);
  cmd->add_option("--summary", o.summary, "Also write the summary as JSON to FILE")->type_name("FILE");
  return cmd;
}

int replay_command(const ReplayCommandOptions& o) {
  // The scene's mass (for wall losses) comes from the stream itself.
  const double mass = StreamReader(o.replay.stream).info().scene.mass;
  Summary summary(mass);
  const double cpu0 = cpu_seconds(), wall0 = wall_seconds();
  const ReplayResult r = replay_stream(o.replay, {&summary}, "granular replay");
  const double cpu = cpu_seconds() - cpu0, wall = wall_seconds() - wall0;
  const std::string digest = format("%016llx", static_cast<unsigned long long>(summary.digest));
  const double rate = cpu > 0 ? static_cast<double>(r.events()) / cpu : 0.0;

  nlohmann::json j;
  j["stream"] = o.replay.stream;
  j["mode"] = replay_mode_name(r.mode);
  j["first_event"] = r.first_event;
  j["end_event"] = r.end_event;
  j["events"] = r.events();
  j["time_start"] = r.time_start;
  j["time_end"] = r.time_end;
  j["pairs"] = summary.pairs;
  j["walls"] = summary.walls;
  j["sieve_reflections"] = summary.reflections;
  j["sieve_escapes"] = summary.escapes;
  j["injections"] = summary.injections;
  if (summary.rest_changes > 0) j["rest_changes"] = summary.rest_changes;  // sleeps and wakes (rest.enabled)
  j["energy_dissipated"] = summary.energy;
  j["samples"] = summary.samples;
  if (summary.samples > 0) j["last_sample_kinetic_energy_per_grain"] = summary.last_sample_ke;
  j["event_digest"] = digest;
  j["stream_complete"] = r.stream_complete;
  j["stopped_early"] = r.stopped_early;
  if (r.stopped_early) j["warning"] = r.warning;
  j["cpu_seconds"] = cpu;
  j["wall_seconds"] = wall;
  j["events_per_cpu_second"] = rate;

  const auto line = [](const char* key, const std::string& value) {
    std::printf("%-20s %s\n", (std::string(key) + ":").c_str(), value.c_str());
  };
  const auto u64 = [](std::uint64_t v) { return std::to_string(v); };
  line("stream", o.replay.stream + (r.stream_complete ? "" : " (incomplete)"));
  line("mode", replay_mode_name(r.mode));
  line("events", format("%llu (rows %llu..%llu)", static_cast<unsigned long long>(r.events()),
                        static_cast<unsigned long long>(r.first_event),
                        static_cast<unsigned long long>(r.end_event > 0 ? r.end_event - 1 : 0)));
  line("simulated time", format("%.9g .. %.9g", r.time_start, r.time_end));
  line("pairs", u64(summary.pairs));
  line("walls", u64(summary.walls));
  line("sieve reflections", u64(summary.reflections));
  line("sieve escapes", u64(summary.escapes));
  line("injections", u64(summary.injections));
  if (summary.rest_changes > 0) line("sleeps and wakes", u64(summary.rest_changes));
  line("energy dissipated", format("%.6g", summary.energy));
  line("samples", u64(summary.samples));
  line("event digest", digest);
  line("events per cpu s", format("%.4g", rate));
  std::fflush(stdout);
  if (!o.summary.empty()) {
    replace_file(o.summary, j.dump(2) + "\n");
  }
  return kExitOk;
}

}  // namespace granular::cli
