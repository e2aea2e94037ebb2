// granular bench — collisions per CPU second on a fixed set of scenes built in
// code, so that numbers from different commits and machines are comparable.
//
// Each case builds its engine, runs an untimed warm-up (melting the lattice, or
// the chute's transient), then runs in chunks until at least --min-time CPU
// seconds have been spent, and reports the rate over the timed part. Cases come
// in groups; "ratio" is a case's rate over the first case of its group, which
// isolates one cost: system size, packing fraction, the per-event record an
// observer asks for, or the gravity feature.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <map>
#include <numbers>
#include <set>
#include <string>
#include <vector>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "progress.hpp"
#include "granular/checkpoint.hpp"
#include "granular/engine.hpp"
#include "granular/scene.hpp"
#include "granular/stream.hpp"

namespace granular::cli {
namespace {

// An observer that wants every record and folds one field of each into a sum,
// so that the cost of building and dispatching records is what gets measured.
class SummingObserver : public Observer {
 public:
  std::uint32_t wants() const override { return kAllEvents; }
  void on_pair(const PairCollision& e) override { sum_ += e.energy_lost; }
  void on_wall(const WallCollision& e) override { sum_ += e.v_after.x; }
  void on_sieve(const SieveEvent& e) override { sum_ += e.v_after.y; }
  void on_injection(const Injection& e) override { sum_ += e.r.y; }
  void on_sample(const Sample& s) override { sum_ += s.time; }

 private:
  double sum_ = 0.0;
};

// The elastic periodic gas at packing fraction `eta`: monodisperse (d = 2),
// mu = 1, a triangular lattice of nx columns and ny rows (ny even, so the
// lattice is periodic in y) with spacing a chosen so that
// eta = n pi / (width height) exactly, width = nx a, height = ny a sqrt(3)/2.
Scene periodic_gas(double eta, int n, bool gravity) {
  Scene s;
  s.name = "bench periodic gas";
  s.source = "<bench>";
  s.domain = DomainKind::kPeriodic;
  s.gravity = gravity ? Vec2{0.0, -1e-9} : Vec2{0.0, 0.0};
  s.grains = n;
  s.eps_d = 0.0;
  s.mu = 1.0;
  s.mu_wall = 1.0;
  s.sieve = false;
  s.init = InitKind::kLattice;
  s.init_temperature = 1.0;
  s.seed = 1;
  const double row = std::sqrt(3.0) / 2.0;  // row spacing / a
  int ny = static_cast<int>(std::lround(std::sqrt(n / row) / 2.0)) * 2;
  ny = std::max(ny, 2);
  const int nx = (n + ny - 1) / ny;
  const double area = n * std::numbers::pi / eta;
  const double a = std::sqrt(area / (nx * ny * row));
  s.width = nx * a;
  s.height = ny * a * row;
  s.inject_height = 0.5 * s.height;  // unused without a sieve; kept inside the domain
  // The engine fits floor(width / spacing) columns and floor(height / row
  // spacing) rows and spreads them evenly over the box; the spacing it is told
  // is a hair under a so that rounding cannot drop a column or a row.
  s.init_spacing = a / s.d_max() * (1.0 - 1e-9);
  return s;
}

// The paper's W = 50 chute (mu = 0.9, p = 0.5): the shipped scene file
// (installed beside the command, else the source tree's) if it is there, else
// the Scene defaults, which describe the same chute.
Scene chute_w50() {
  try {
    return load_scene(find_installed_file("scenes/chute-w50-mu0.9-p0.5.toml", GRANULAR_DATA_DIR));
  } catch (const std::runtime_error&) {
    Scene s;
    s.name = "chute W = 50 (built in)";
    s.source = "<bench>";
    return s;
  }
}

struct Case {
  std::string name;
  std::string group;  // cases of a group are compared with the group's first case
  bool quick;         // part of --quick
  std::function<Scene()> scene;
  double warmup_per_grain;  // untimed collisions per grain before timing
  bool observer = false;    // attach a SummingObserver for the timed part
};

std::vector<Case> all_cases() {
  std::vector<Case> cases;
  for (double eta : {0.72, 0.80}) {
    const std::string group = format("periodic-eta%.2f", eta);
    for (int n : {1000, 10000, 100000, 1000000}) {
      cases.push_back(
          {format("%s-n%d", group.c_str(), n), group, n <= 10000, [=] { return periodic_gas(eta, n, false); }, 20.0});
    }
  }
  cases.push_back({"chute-w50", "chute-w50", true, chute_w50, 50.0});
  cases.push_back({"chute-w50-observer", "chute-w50", true, chute_w50, 50.0, true});
  // The shipped chute uses the TC model (tc = 1e-4); without it the collision
  // rate is about the same, the simulated time per CPU second is not (what the
  // model changes in the physics: granular tradeoff, docs/tradeoffs.md).
  cases.push_back({"chute-w50-no-model", "chute-w50", true,
                   [] {
                     Scene s = chute_w50();
                     s.collapse_model = CollapseModel::kNone;
                     return s;
                   },
                   50.0});
  // The gravity group repeats its baseline so that the group is self-contained;
  // a case measured already is not measured again.
  cases.push_back({"periodic-eta0.72-n10000", "gravity", true, [] { return periodic_gas(0.72, 10000, false); }, 20.0});
  cases.push_back(
      {"periodic-eta0.72-n10000-gravity", "gravity", true, [] { return periodic_gas(0.72, 10000, true); }, 20.0});
  return cases;
}

struct Measurement {
  std::size_t grains = 0;
  double packing_fraction = 0.0;
  std::uint64_t collisions = 0;
  std::uint64_t events = 0;
  double simulated = 0.0;  // [time] simulated time of the timed part
  double cpu = 0.0;
  double rate() const { return cpu > 0 ? static_cast<double>(collisions) / cpu : 0.0; }
  double time_rate() const { return cpu > 0 ? simulated / cpu : 0.0; }
  double event_rate() const { return cpu > 0 ? static_cast<double>(events) / cpu : 0.0; }
};

void run_or_throw(Engine& engine, std::uint64_t collisions, const std::string& name) {
  const RunResult r = engine.run({.collisions = collisions});
  if (r.reason == StopReason::kCollapse) throw CollapseError(name + ": " + r.message);
}

Measurement measure(const Case& c, double min_time) {
  Engine engine(c.scene());
  const std::size_t n = engine.grains();
  const auto warmup = static_cast<std::uint64_t>(c.warmup_per_grain * static_cast<double>(n));
  if (warmup > 0) run_or_throw(engine, warmup, c.name);
  SummingObserver observer;
  if (c.observer) engine.attach(&observer);

  const Counters before = engine.counters();
  const double t0 = engine.time();
  const double cpu0 = cpu_seconds();
  std::uint64_t chunk = 10000;  // first guess; then ~0.1 s per chunk
  double elapsed = 0.0;
  while (true) {
    run_or_throw(engine, chunk, c.name);
    elapsed = cpu_seconds() - cpu0;
    if (elapsed >= min_time) break;
    // Aim for chunks of ~0.1 s, never past the end by much.
    const double done = static_cast<double>(engine.counters().collisions - before.collisions);
    const double per_second = elapsed > 0 ? done / elapsed : 1e6;
    const double target = per_second * std::clamp(min_time - elapsed, 0.01, 0.1);
    chunk = static_cast<std::uint64_t>(std::max(1000.0, target));
  }
  const Counters after = engine.counters();
  Measurement m;
  m.grains = n;
  m.packing_fraction = engine.packing_fraction();
  m.collisions = after.collisions - before.collisions;
  m.events = after.events - before.events;
  m.simulated = engine.time() - t0;
  m.cpu = elapsed;
  return m;
}

// --- granular bench --streams ---------------------------------------------------
//
// The cost of recording and the speed of replay, on the W = 50 chute: every
// case restores the same warmed-up state (a checkpoint), records the same
// collisions with one RecorderOptions, and is compared with the same
// collisions unrecorded, run in this process before and after the cases.
// Then each stream is replayed into an observer that wants every event.

struct StreamCase {
  std::string name;
  RecorderOptions options;
};

std::vector<StreamCase> stream_cases() {
  auto opts = [](StreamProfile p, StreamPrecision prec, int level, bool checksum) {
    RecorderOptions o;
    o.profile = p;
    o.precision = prec;
    o.compression = level;
    o.checksum = checksum;
    return o;
  };
  const auto kMin = StreamProfile::kMinimal, kFull = StreamProfile::kFull;
  const auto k64 = StreamPrecision::kFloat64, k32 = StreamPrecision::kFloat32;
  return {
      {"minimal", opts(kMin, k64, 0, true)},  // the minimal profile's defaults
      {"minimal-nochecksum", opts(kMin, k64, 0, false)},
      {"minimal-deflate1", opts(kMin, k64, 1, true)},
      {"full-f64", opts(kFull, k64, 0, true)},  // the full profile's defaults
      {"full-f64-nochecksum", opts(kFull, k64, 0, false)},
      {"full-f64-deflate1", opts(kFull, k64, 1, true)},
      {"full-f32", opts(kFull, k32, 0, true)},
      {"full-f32-deflate1", opts(kFull, k32, 1, true)},
  };
}

// Wants every event and folds one field of each into a sum (as the engine
// benchmark's observer does).
class SumAll : public Observer {
 public:
  std::uint32_t wants() const override { return kAllEvents; }
  void on_pair(const PairCollision& e) override {
    sum_ += e.energy_lost + e.r2.x;
    ++events;
  }
  void on_wall(const WallCollision& e) override {
    sum_ += e.v_after.x;
    ++events;
  }
  void on_sieve(const SieveEvent& e) override {
    sum_ += e.v_after.y;
    ++events;
  }
  void on_injection(const Injection& e) override {
    sum_ += e.r.y;
    ++events;
  }
  std::uint64_t events = 0;
  double sum() const { return sum_; }

 private:
  double sum_ = 0.0;
};

struct Timed {
  double cpu = 0.0, wall = 0.0;
};

template <typename F>
Timed timed(F&& f) {
  const double c0 = cpu_seconds(), w0 = wall_seconds();
  f();
  return {cpu_seconds() - c0, wall_seconds() - w0};
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

int bench_streams(const BenchOptions& o) {
  const double min_time = o.min_time > 0 ? o.min_time : (o.quick ? 0.5 : 1.0);
  const int reps = o.quick ? 1 : 3;  // pairs (unrecorded, recorded) per case; medians reported
  namespace fs = std::filesystem;
  const bool keep = !o.stream_dir.empty();
  const fs::path dir = keep ? fs::path(o.stream_dir)
                            : fs::temp_directory_path() / ("granular-bench-streams-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string start = (dir / "start.h5").string();
  {
    Engine engine(chute_w50());
    run_or_throw(engine, static_cast<std::uint64_t>(50.0 * static_cast<double>(engine.grains())), "chute-w50");
    granular::write_checkpoint(engine, start);
  }
  // Collisions per run: about min_time CPU seconds of the unrecorded engine.
  std::uint64_t collisions = 0;
  {
    Engine probe = granular::read_checkpoint(start);
    const Timed t = timed([&] { run_or_throw(probe, 200'000, "chute-w50"); });
    collisions = static_cast<std::uint64_t>(std::max(2e5, 2e5 * min_time / std::max(t.cpu, 1e-3)));
    collisions = (collisions / 200'000 + 1) * 200'000;
  }
  // The engine driven as granular run drives it: calls of 200 000 collisions.
  auto drive = [&](Engine& engine) {
    for (std::uint64_t done = 0; done < collisions; done += 200'000) run_or_throw(engine, 200'000, "chute-w50");
  };
  auto baseline = [&] {
    Engine engine = granular::read_checkpoint(start);
    return timed([&] { drive(engine); });
  };

  struct Result {
    std::string name;
    const StreamCase* c;
    std::uint64_t rows = 0, file_bytes = 0, column_bytes = 0;
    double record_cpu = 0, record_wall = 0, base_cpu = 0, ratio = 0;
    std::string auto_mode;
    double replay_auto = 0, replay_columns = 0, replay_unverified = 0;  // CPU seconds
    bool has_columns = false, has_unverified = false;
  };
  std::vector<Result> results;
  std::vector<double> all_base;
  for (const StreamCase& c : stream_cases()) {
    if (!o.cases.empty() && std::find(o.cases.begin(), o.cases.end(), c.name) == o.cases.end()) continue;
    Result r;
    r.name = c.name;
    r.c = &c;
    const std::string path = (dir / (c.name + ".h5")).string();
    std::vector<double> base, rec, wall, ratio;
    for (int k = 0; k < reps; ++k) {
      base.push_back(baseline().cpu);
      Engine engine = granular::read_checkpoint(start);
      const Timed t = timed([&] {
        Recorder recorder(path, engine, c.options);
        engine.attach(&recorder);
        drive(engine);
        recorder.close();
        r.rows = recorder.rows();
      });
      rec.push_back(t.cpu);
      wall.push_back(t.wall);
      ratio.push_back(t.cpu > 0 ? base.back() / t.cpu : 0.0);
    }
    all_base.insert(all_base.end(), base.begin(), base.end());
    r.base_cpu = median(base);
    r.record_cpu = median(rec);
    r.record_wall = median(wall);
    r.ratio = median(ratio);
    StreamReader stream(path);
    r.file_bytes = stream.info().file_bytes;
    r.column_bytes = stream.info().event_bytes;
    auto replay = [&](ReplayOptions ro) {
      std::vector<double> cpu;
      ReplayMode mode = ReplayMode::kAuto;
      for (int k = 0; k < reps; ++k) {
        SumAll sum;
        const Timed t = timed([&] { mode = stream.replay({&sum}, ro).mode; });
        if (sum.events != r.rows) throw std::runtime_error(c.name + ": replay delivered a different number of events");
        cpu.push_back(t.cpu);
      }
      return std::make_pair(median(cpu), mode);
    };
    const auto a = replay({});
    r.replay_auto = a.first;
    r.auto_mode = replay_mode_name(a.second);
    if (c.options.profile == StreamProfile::kFull && a.second != ReplayMode::kColumns) {
      r.replay_columns = replay({.mode = ReplayMode::kColumns}).first;
      r.has_columns = true;
    }
    if (c.options.profile == StreamProfile::kFull && c.options.compression == 0 && c.options.checksum) {
      r.replay_unverified = replay({.mode = ReplayMode::kColumns, .verify_checksums = false}).first;
      r.has_unverified = true;
    }
    if (!keep) fs::remove(path);
    results.push_back(r);
    if (!o.json) std::fprintf(stderr, "bench --streams: %s done\n", c.name.c_str());
  }
  if (!keep) fs::remove_all(dir);

  const double base_cpu = median(all_base);
  const double rows_ref = results.empty() ? 0.0 : static_cast<double>(results.front().rows);
  auto rate = [](double n, double sec) { return sec > 0 ? n / sec : 0.0; };
  if (o.json) {
    nlohmann::json b;
    b["case"] = "unrecorded";
    b["collisions"] = collisions;
    b["events_recordable"] = rows_ref;
    b["cpu_seconds"] = base_cpu;
    b["events_per_cpu_second"] = rate(rows_ref, base_cpu);
    b["repetitions"] = reps;
    std::printf("%s\n", b.dump().c_str());
    for (const Result& r : results) {
      const double n = static_cast<double>(r.rows);
      nlohmann::json j;
      j["case"] = r.name;
      j["profile"] = r.c->options.profile == StreamProfile::kMinimal ? "minimal" : "full";
      j["precision"] = r.c->options.precision == StreamPrecision::kFloat32 ? "float32" : "float64";
      j["compression"] = r.c->options.compression;
      j["checksum"] = r.c->options.checksum;
      j["events"] = r.rows;
      j["record_cpu_seconds"] = r.record_cpu;
      j["record_wall_seconds"] = r.record_wall;
      j["record_events_per_cpu_second"] = rate(n, r.record_cpu);
      j["speed_ratio_to_unrecorded"] = r.ratio;
      j["file_bytes"] = r.file_bytes;
      j["bytes_per_event"] = rate(static_cast<double>(r.file_bytes), n);
      j["column_bytes_per_event"] = rate(static_cast<double>(r.column_bytes), n);
      j["replay_mode"] = r.auto_mode;
      j["replay_events_per_cpu_second"] = rate(n, r.replay_auto);
      if (r.has_columns) j["replay_columns_events_per_cpu_second"] = rate(n, r.replay_columns);
      if (r.has_unverified) j["replay_unverified_events_per_cpu_second"] = rate(n, r.replay_unverified);
      std::printf("%s\n", j.dump().c_str());
    }
    return kExitOk;
  }
  std::printf(
      "W = 50 chute, %llu collisions per run (%.0f recordable events); rates per CPU second;\n"
      "medians of %d runs, each recorded run paired with an unrecorded one\n",
      static_cast<unsigned long long>(collisions), rows_ref, reps);
  std::printf("unrecorded: %.4g events/cpu-s\n\n", rate(rows_ref, base_cpu));
  std::printf("%-24s %12s %7s %9s %9s %-10s %12s %12s %12s\n", "case", "rec ev/cpu-s", "ratio", "B/event", "col B/ev",
              "replay", "replay ev/s", "columns", "unverified");
  for (const Result& r : results) {
    const double n = static_cast<double>(r.rows);
    std::printf("%-24s %12.4g %7.3f %9.2f %9.2f %-10s %12.4g %12s %12s\n", r.name.c_str(), rate(n, r.record_cpu),
                r.ratio, rate(static_cast<double>(r.file_bytes), n), rate(static_cast<double>(r.column_bytes), n),
                r.auto_mode.c_str(), rate(n, r.replay_auto),
                r.has_columns ? format("%.4g", rate(n, r.replay_columns)).c_str() : "-",
                r.has_unverified ? format("%.4g", rate(n, r.replay_unverified)).c_str() : "-");
  }
  return kExitOk;
}

constexpr const char* kHeader = "%-34s %8s %7s %12s %7s %13s %13s %12s %6s%s\n";
constexpr const char* kRow = "%-34s %8zu %7.4f %12llu %7.2f %13.4g %13.4g %12.4g %6s%s\n";

// A saved `granular bench --json` run: per case, its collision and
// simulated-time rates.
struct Saved {
  double rate = 0.0, time_rate = 0.0;
  std::size_t grains = 0;
};

std::map<std::string, Saved> read_saved(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "r");
  if (!f) throw UsageError("--compare " + path + ": cannot open the file");
  std::map<std::string, Saved> out;
  std::string line;
  int lineno = 0;
  char buf[4096];
  auto parse = [&](const std::string& text) {
    ++lineno;
    if (text.find_first_not_of(" \t\r\n") == std::string::npos) return;
    const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
    const std::string at = "--compare " + path + ":" + std::to_string(lineno) + ": ";
    if (j.is_discarded() || !j.is_object())
      throw UsageError(at + "not a JSON object (expected granular bench --json output)");
    if (!j.contains("case") || !j["case"].is_string() || !j.contains("collisions_per_cpu_second") ||
        !j["collisions_per_cpu_second"].is_number()) {
      throw UsageError(at + "no \"case\" or \"collisions_per_cpu_second\" (expected granular bench --json output)");
    }
    Saved s;
    s.rate = j["collisions_per_cpu_second"].get<double>();
    if (j.contains("simulated_time_per_cpu_second") && j["simulated_time_per_cpu_second"].is_number()) {
      s.time_rate = j["simulated_time_per_cpu_second"].get<double>();
    }
    if (j.contains("grains") && j["grains"].is_number_unsigned()) s.grains = j["grains"].get<std::size_t>();
    out[j["case"].get<std::string>()] = s;
  };
  while (std::fgets(buf, sizeof buf, f)) {
    line += buf;
    if (!line.empty() && line.back() == '\n') {
      parse(line);
      line.clear();
    }
  }
  const bool bad = std::ferror(f) != 0;
  std::fclose(f);
  if (bad) throw UsageError("--compare " + path + ": read error");
  if (!line.empty()) parse(line);
  if (out.empty())
    throw UsageError("--compare " + path + ": no cases in the file (expected granular bench --json output)");
  return out;
}

}  // namespace

CLI::App* add_bench_command(CLI::App& app, BenchOptions& o) {
  CLI::App* cmd = app.add_subcommand("bench",
                                     "Measure collisions per CPU second on built-in scenes.\n"
                                     "Groups: periodic elastic gas at eta = 0.72 and 0.80 for N = 1e3 .. 1e6;\n"
                                     "the W = 50 chute without and with an observer of every event; the\n"
                                     "periodic gas without and with a tiny gravity. ratio = rate / rate of the\n"
                                     "first case of the group.");
  cmd->add_flag("--json", o.json, "One JSON object per line per case instead of a table");
  cmd->add_flag("--quick", o.quick, "Only the small cases (N <= 1e4), 0.5 s each");
  cmd->add_option("--case", o.cases, "Run only this case (repeatable; see --list)")->type_name("NAME");
  cmd->add_option("--min-time", o.min_time, "CPU seconds to time each case (default 2; --quick 0.5)")
      ->type_name("SECONDS")
      ->check(CLI::PositiveNumber);
  cmd->add_flag("--list", o.list, "Print the case names and exit");
  cmd->add_flag("--streams", o.streams,
                "Event streams instead: recording cost and bytes per event for each profile, precision and\n"
                "compression, and replay speed (W = 50 chute; --case selects stream cases)");
  cmd->add_option("--compare", o.compare,
                  "A saved --json run of the same cases: print each case's collision rate over the saved one\n"
                  "(column 'vs saved'; JSON: compare_ratio, compare_time_ratio)")
      ->type_name("FILE");
  cmd->add_option("--stream-dir", o.stream_dir,
                  "With --streams: keep the streams in DIR (default: a temporary directory, removed)")
      ->type_name("DIR");
  return cmd;
}

int bench_command(const BenchOptions& o) {
  if (o.streams) {
    if (!o.compare.empty()) throw UsageError("--compare applies to the engine cases, not --streams");
    if (o.list) {
      for (const StreamCase& c : stream_cases()) std::printf("%s\n", c.name.c_str());
      return kExitOk;
    }
    for (const std::string& name : o.cases) {
      const auto all = stream_cases();
      if (std::none_of(all.begin(), all.end(), [&](const StreamCase& c) { return c.name == name; })) {
        throw UsageError("--case " + name + ": no such stream case (granular bench --streams --list shows them)");
      }
    }
    return bench_streams(o);
  }
  if (!o.stream_dir.empty()) throw UsageError("--stream-dir needs --streams");
  const std::map<std::string, Saved> saved = o.compare.empty() ? std::map<std::string, Saved>{} : read_saved(o.compare);
  const bool comparing = !o.compare.empty();
  const std::vector<Case> cases = all_cases();
  if (o.list) {
    std::set<std::string> listed;
    for (const Case& c : cases) {
      if (listed.insert(c.name).second) std::printf("%-34s %s\n", c.name.c_str(), c.quick ? "(quick)" : "");
    }
    return kExitOk;
  }
  for (const std::string& name : o.cases) {
    if (std::none_of(cases.begin(), cases.end(), [&](const Case& c) { return c.name == name; })) {
      throw UsageError("--case " + name + ": no such case (granular bench --list shows them)");
    }
  }
  const double min_time = o.min_time > 0 ? o.min_time : (o.quick ? 0.5 : 2.0);
  const auto selected = [&](const Case& c) {
    if (!o.cases.empty()) return std::find(o.cases.begin(), o.cases.end(), c.name) != o.cases.end();
    return !o.quick || c.quick;
  };

  if (!o.json) {
    std::printf(kHeader, "case", "grains", "eta", "collisions", "cpu s", "coll/cpu-s", "events/cpu-s", "time/cpu-s",
                "ratio", comparing ? "  vs saved" : "");
    std::fflush(stdout);
  }
  std::map<std::string, std::string> group_first;  // group -> name of its first case
  for (const Case& c : cases) group_first.try_emplace(c.group, c.name);
  std::map<std::string, Measurement> done;  // each case is measured once
  std::string last_group;
  // Progress in a log (progress.hpp): which case, of how many.
  std::set<std::string> to_measure;
  for (const Case& c : cases) {
    if (selected(c)) to_measure.insert(c.name);
  }
  Progress progress("granular bench", false);
  for (const Case& c : cases) {
    if (!selected(c)) continue;
    const bool repeat = done.contains(c.name);
    if (!repeat) {
      progress.start(format("case %zu of %zu, %s", done.size() + 1, to_measure.size(), c.name.c_str()));
      done[c.name] = measure(c, min_time);
      progress.clear();
    }
    const Measurement& m = done[c.name];
    // The ratio needs the group's first case, which precedes c in the table.
    const auto base = done.find(group_first[c.group]);
    const bool has_ratio = base != done.end() && base->second.rate() > 0;
    const double ratio = has_ratio ? m.rate() / base->second.rate() : 0.0;
    if (repeat && (o.json || !o.cases.empty())) continue;  // a repeated baseline row
    // Against the saved run: the same case with the same grain count.
    const auto old = saved.find(c.name);
    const bool has_cmp =
        old != saved.end() && old->second.rate > 0 && (old->second.grains == 0 || old->second.grains == m.grains);
    const double cmp = has_cmp ? m.rate() / old->second.rate : 0.0;
    const double cmp_time = has_cmp && old->second.time_rate > 0 ? m.time_rate() / old->second.time_rate : 0.0;
    if (o.json) {
      nlohmann::json j;
      j["case"] = c.name;
      j["group"] = c.group;
      j["grains"] = m.grains;
      j["packing_fraction"] = m.packing_fraction;
      j["collisions"] = m.collisions;
      j["events"] = m.events;
      j["cpu_seconds"] = m.cpu;
      j["collisions_per_cpu_second"] = m.rate();
      j["events_per_cpu_second"] = m.event_rate();
      j["simulated_time"] = m.simulated;
      j["simulated_time_per_cpu_second"] = m.time_rate();
      j["ratio"] = has_ratio ? nlohmann::json(ratio) : nlohmann::json(nullptr);
      j["min_time"] = min_time;
      if (comparing) {
        j["compare_ratio"] = has_cmp ? nlohmann::json(cmp) : nlohmann::json(nullptr);
        j["compare_time_ratio"] = cmp_time > 0 ? nlohmann::json(cmp_time) : nlohmann::json(nullptr);
      }
      std::printf("%s\n", j.dump().c_str());
    } else {
      if (!last_group.empty() && c.group != last_group) std::printf("\n");
      std::printf(kRow, c.name.c_str(), m.grains, m.packing_fraction, static_cast<unsigned long long>(m.collisions),
                  m.cpu, m.rate(), m.event_rate(), m.time_rate(), has_ratio ? format("%.3f", ratio).c_str() : "-",
                  comparing ? format("  %8s", has_cmp ? format("%.3f", cmp).c_str() : "-").c_str() : "");
    }
    last_group = c.group;
    std::fflush(stdout);
  }
  return kExitOk;
}

}  // namespace granular::cli
