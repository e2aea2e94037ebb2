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

#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "granular/engine.hpp"
#include "granular/scene.hpp"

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

// The paper's W = 50 chute (mu = 0.9, p = 0.5): the shipped scene file if it
// is there, else the Scene defaults, which describe the same chute.
Scene chute_w50() {
  const std::filesystem::path file =
      std::filesystem::path(GRANULAR_DATA_DIR) / "scenes" / "chute-w50-mu0.9-p0.5.toml";
  if (std::filesystem::exists(file)) return load_scene(file.string());
  Scene s;
  s.name = "chute W = 50 (built in)";
  s.source = "<bench>";
  return s;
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
      cases.push_back({format("%s-n%d", group.c_str(), n), group, n <= 10000,
                       [=] { return periodic_gas(eta, n, false); }, 20.0});
    }
  }
  cases.push_back({"chute-w50", "chute-w50", true, chute_w50, 50.0});
  cases.push_back({"chute-w50-observer", "chute-w50", true, chute_w50, 50.0, true});
  // The gravity group repeats its baseline so that the group is self-contained;
  // a case measured already is not measured again.
  cases.push_back({"periodic-eta0.72-n10000", "gravity", true,
                   [] { return periodic_gas(0.72, 10000, false); }, 20.0});
  cases.push_back({"periodic-eta0.72-n10000-gravity", "gravity", true,
                   [] { return periodic_gas(0.72, 10000, true); }, 20.0});
  return cases;
}

struct Measurement {
  std::size_t grains = 0;
  double packing_fraction = 0.0;
  std::uint64_t collisions = 0;
  std::uint64_t events = 0;
  double cpu = 0.0;
  double rate() const { return cpu > 0 ? static_cast<double>(collisions) / cpu : 0.0; }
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
  m.cpu = elapsed;
  return m;
}

constexpr const char* kHeader = "%-34s %8s %7s %12s %7s %13s %13s %6s\n";
constexpr const char* kRow = "%-34s %8zu %7.4f %12llu %7.2f %13.4g %13.4g %6s\n";

}  // namespace

CLI::App* add_bench_command(CLI::App& app, BenchOptions& o) {
  CLI::App* cmd = app.add_subcommand(
      "bench",
      "Measure collisions per CPU second on built-in scenes.\n"
      "Groups: periodic elastic gas at eta = 0.72 and 0.80 for N = 1e3 .. 1e6;\n"
      "the W = 50 chute without and with an observer of every event; the\n"
      "periodic gas without and with a tiny gravity. ratio = rate / rate of the\n"
      "first case of the group.");
  cmd->add_flag("--json", o.json, "One JSON object per line per case instead of a table");
  cmd->add_flag("--quick", o.quick, "Only the small cases (N <= 1e4), 0.5 s each");
  cmd->add_option("--case", o.cases, "Run only this case (repeatable; see --list)")
      ->type_name("NAME");
  cmd->add_option("--min-time", o.min_time, "CPU seconds to time each case (default 2; --quick 0.5)")
      ->type_name("SECONDS")
      ->check(CLI::PositiveNumber);
  cmd->add_flag("--list", o.list, "Print the case names and exit");
  return cmd;
}

int bench_command(const BenchOptions& o) {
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
    std::printf(kHeader, "case", "grains", "eta", "collisions", "cpu s", "coll/cpu-s", "events/cpu-s",
                "ratio");
    std::fflush(stdout);
  }
  std::map<std::string, std::string> group_first;  // group -> name of its first case
  for (const Case& c : cases) group_first.try_emplace(c.group, c.name);
  std::map<std::string, Measurement> done;  // each case is measured once
  std::string last_group;
  for (const Case& c : cases) {
    if (!selected(c)) continue;
    const bool repeat = done.contains(c.name);
    if (!repeat) done[c.name] = measure(c, min_time);
    const Measurement& m = done[c.name];
    // The ratio needs the group's first case, which precedes c in the table.
    const auto base = done.find(group_first[c.group]);
    const bool has_ratio = base != done.end() && base->second.rate() > 0;
    const double ratio = has_ratio ? m.rate() / base->second.rate() : 0.0;
    if (repeat && (o.json || !o.cases.empty())) continue;  // a repeated baseline row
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
      j["ratio"] = has_ratio ? nlohmann::json(ratio) : nlohmann::json(nullptr);
      j["min_time"] = min_time;
      std::printf("%s\n", j.dump().c_str());
    } else {
      if (!last_group.empty() && c.group != last_group) std::printf("\n");
      std::printf(kRow, c.name.c_str(), m.grains, m.packing_fraction,
                  static_cast<unsigned long long>(m.collisions), m.cpu, m.rate(), m.event_rate(),
                  has_ratio ? format("%.3f", ratio).c_str() : "-");
    }
    last_group = c.group;
    std::fflush(stdout);
  }
  return kExitOk;
}

}  // namespace granular::cli
