// granular tradeoff — what each knob costs and what it changes, measured.
//
// The scene is brought to a steady state once (the transient) and that state
// is kept (a checkpoint, DIR/steady.h5, and the grains in memory). Every value
// of every knob then starts an engine from the same grains, runs the same
// simulated time with the estimators that measure the observables, and is
// compared with the knob's most accurate value: deviation_sigma =
// (x - x_ref) / sqrt(err^2 + err_ref^2), with each run's own block-averaged
// errors (docs/estimators.md). Runs from one state decorrelate within a few
// collision times, so over the measured time they are independent estimates.
//
// Knob kinds (docs/tradeoffs.md):
//   scene      a scene key (tc, v_threshold, collapse_model, sync_every, or any
//              TABLE.KEY): changes the trajectory; the engine's own speed is
//              measured in a second run without observers;
//   estimator  cells, window: the same trajectory measured differently;
//   stream     precision, compression: the run is recorded and the
//              observables come from replaying the stream (storage against
//              exactness);
//   fit        bootstrap: the replicates of the free-time power-law fit.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "progress.hpp"
#include "granular/checkpoint.hpp"
#include "granular/engine.hpp"
#include "granular/estimators/blocking.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/fit/powerlaw.hpp"
#include "granular/scene.hpp"
#include "granular/stream.hpp"

namespace granular::cli {

struct TradeoffOptions {
  std::string scene;
  std::vector<std::string> knobs;  // --knob KEY=V1,V2,...
  double time = 0.0;               // --time T (0: 40, quick 8)
  std::string transient;           // --transient COUNT ("" : 2e7, quick 7e6)
  double window = 0.0;             // --window DT (0: T / 200)
  double at = 100.0;               // --at Y: the height of the profiles
  bool quick = false;
  bool free_times = false;             // --free-times: add alpha (free-time density exponent)
  std::string out;                     // --out DIR
  std::string python;                  // --python (the plot)
  std::vector<std::string> scene_set;  // --scene-set TABLE.KEY=VALUE: the reference scene's keys
  CLI::App* command = nullptr;
};

namespace {

namespace fs = std::filesystem;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double ratio_or_nan(double a, double b) { return b > 0 ? a / b : kNaN; }

enum class KnobKind { kScene, kEstimator, kStream, kFit };

struct Knob {
  std::string name;
  KnobKind kind = KnobKind::kScene;
  std::vector<std::string> values;
  std::size_t reference = 0;  // index of the most accurate value
  std::string rule;           // why that one (shown in the table)
};

double number(const std::string& text, const std::string& knob) {
  std::size_t used = 0;
  double v = kNaN;
  try {
    v = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || !std::isfinite(v)) throw UsageError("--knob " + knob + ": " + text + " is not a number");
  return v;
}

std::size_t index_of(const std::vector<std::string>& v, const std::string& knob, bool smallest) {
  std::size_t best = 0;
  for (std::size_t k = 1; k < v.size(); ++k) {
    const double a = number(v[k], knob), b = number(v[best], knob);
    if (smallest ? a < b : a > b) best = k;
  }
  return best;
}

Knob parse_knob(const std::string& text) {
  const std::size_t eq = text.find('=');
  if (eq == std::string::npos || eq == 0 || eq + 1 == text.size()) {
    throw UsageError("--knob " + text + ": must be KEY=V1,V2,... (e.g. tc=0,1e-5,1e-4)");
  }
  Knob k;
  k.name = text.substr(0, eq);
  for (std::size_t a = eq + 1;;) {
    const std::size_t b = text.find(',', a);
    k.values.push_back(text.substr(a, b == std::string::npos ? std::string::npos : b - a));
    if (k.values.back().empty()) throw UsageError("--knob " + text + ": an empty value");
    if (b == std::string::npos) break;
    a = b + 1;
  }
  const std::string& n = k.name;
  if (n == "tc" || n == "v_threshold" || n == "sync_every") {
    k.reference = index_of(k.values, text, true);
    k.rule = n == "sync_every" ? "the most frequent synchronisation" : "the weakest guard (0: no collapse model)";
    for (const std::string& v : k.values) {
      if (number(v, text) < 0) throw UsageError("--knob " + text + ": values must be >= 0");
    }
  } else if (n == "collapse_model") {
    const auto none = std::find(k.values.begin(), k.values.end(), "none");
    k.reference = none == k.values.end() ? 0 : std::size_t(none - k.values.begin());
    k.rule = "none (the scene's mu always)";
  } else if (n == "cells") {
    k.kind = KnobKind::kEstimator;
    std::size_t best = 0;
    double most = -1;
    for (std::size_t i = 0; i < k.values.size(); ++i) {
      const std::size_t x = k.values[i].find('x');
      if (x == std::string::npos) throw UsageError("--knob " + text + ": cells are written NXxNY, e.g. 25x150");
      const double cells = number(k.values[i].substr(0, x), text) * number(k.values[i].substr(x + 1), text);
      if (cells > most) most = cells, best = i;
    }
    k.reference = best;
    k.rule = "the finest grid";
  } else if (n == "window") {
    k.kind = KnobKind::kEstimator;
    k.reference = index_of(k.values, text, true);
    k.rule = "the shortest window (most windows)";
  } else if (n == "precision") {
    k.kind = KnobKind::kStream;
    for (const std::string& v : k.values) {
      if (v != "float64" && v != "float32") throw UsageError("--knob " + text + ": precision is float64 or float32");
    }
    const auto f64 = std::find(k.values.begin(), k.values.end(), "float64");
    k.reference = f64 == k.values.end() ? 0 : std::size_t(f64 - k.values.begin());
    k.rule = "float64 (exact)";
  } else if (n == "compression") {
    k.kind = KnobKind::kStream;
    for (const std::string& v : k.values) {
      const double c = number(v, text);
      if (c < 0 || c > 9 || c != std::floor(c)) throw UsageError("--knob " + text + ": compression is a level 0-9");
    }
    k.reference = index_of(k.values, text, true);
    k.rule = "the lowest level (all levels are lossless)";
  } else if (n == "bootstrap") {
    k.kind = KnobKind::kFit;
    for (const std::string& v : k.values) {
      const double b = number(v, text);
      if (b < 1 || b != std::floor(b)) throw UsageError("--knob " + text + ": replicates are integers >= 1");
    }
    k.reference = index_of(k.values, text, false);
    k.rule = "the most replicates";
  } else if (n.find('.') != std::string::npos) {
    k.rule = "the first value given";
  } else {
    throw UsageError("--knob " + text +
                     ": unknown knob (tc, v_threshold, collapse_model, sync_every, cells, window, precision, "
                     "compression, bootstrap, or a scene key TABLE.KEY)");
  }
  return k;
}

// The scene keys a scene knob's value sets.
std::vector<std::string> scene_assignments(const Knob& k, const std::string& v) {
  if (k.name == "tc" || k.name == "v_threshold") {
    if (number(v, k.name) == 0) return {"collisions.collapse_model=none"};
    return {std::string("collisions.collapse_model=") + (k.name == "tc" ? "tc" : "threshold"),
            "collisions." + k.name + "=" + v};
  }
  if (k.name == "collapse_model") return {"collisions.collapse_model=" + v};
  if (k.name == "sync_every") return {"engine.sync_every=" + std::to_string(parse_count(v, "--knob sync_every"))};
  return {k.name + "=" + v};
}

struct Observable {
  std::string name, unit, description;
  double value = kNaN, error = kNaN;
  bool converged = false;
};

// One measured run of one knob value.
struct Row {
  std::string knob, value;
  bool reference = false;
  std::uint64_t collisions = 0;
  double simulated = 0.0, cpu = 0.0;                   // of the run that gave the observables
  double engine_rate = kNaN, engine_time_rate = kNaN;  // scene knobs: engine alone
  GuardStats guard;
  std::string error;  // the run failed (e.g. injection failure): why; nothing else is set
  double bytes_per_event = kNaN, replay_cpu = kNaN;  // stream knobs
  double fit_cpu = kNaN;                             // fit knobs
  std::vector<Observable> observables;
};

struct Setup {
  Scene scene;                     // the scene as given (the reference for every knob)
  std::vector<GrainState> grains;  // the steady state
  double duration = 0.0, window = 0.0, at = 100.0;
  bool free_times = false;
  fs::path dir;
};

std::unique_ptr<estimators::EstimatorSet> observers(const Setup& s, const Scene& scene, const std::string& cells,
                                                    double window, bool free_times) {
  std::vector<std::string> set{"window=" + estimators::format_number(window),
                               "slices=" + estimators::format_number(s.at)};
  if (!cells.empty()) set.push_back("cells=" + cells);
  std::string list = "profiles,stress";
  if (free_times) {
    list += ",free-times";
    // The flights that start in the centre of the dense column around the
    // profiles' height: tools/reproduce.sh's region (-10, 10) x (60, 130) for
    // the W = 50 chute at y = 100, scaled with W.
    set.push_back("free-times.region=" + estimators::format_number(-0.2 * scene.width) + "," +
                  estimators::format_number(0.2 * scene.width) + "," + estimators::format_number(s.at - 40) + "," +
                  estimators::format_number(s.at + 30));
  }
  return make_estimator_set(scene, list, set);
}

// Element `index` of result `name` (and its error bars) of estimator `who`.
Observable pick(estimators::EstimatorSet& set, const std::string& who, const std::string& name, std::size_t index,
                std::string label, std::string description) {
  namespace es = granular::estimators;
  const es::Estimator* e = set.find(who);
  Observable o;
  o.name = std::move(label);
  o.description = std::move(description);
  if (e == nullptr) return o;
  const auto& res = e->results();
  const es::NamedArray& a = es::find_array(res, name);
  o.unit = a.unit;
  if (index >= a.size()) return o;
  o.value = a.f64[index];
  o.error = es::find_array(res, name + "_err").f64[index];
  o.converged = es::find_array(res, name + "_converged").i64[index] != 0 && std::isfinite(o.error);
  return o;
}

// The observables of docs/tradeoffs.md from the estimators and the per-window
// counters of the run.
std::vector<Observable> measure(estimators::EstimatorSet& set, const std::vector<double>& dissipation_per_window,
                                double window, std::size_t bootstrap) {
  namespace es = granular::estimators;
  const es::Estimator* prof = set.find("profiles");
  const std::size_t nx = prof != nullptr ? std::size_t(prof->grid().nx) : 0;
  const std::size_t ic = nx / 2;  // the centre column (the one right of x = 0 when nx is even)
  std::vector<Observable> out;
  out.push_back(pick(set, "profiles", "slice_bulk_packing_fraction", 0, "packing_fraction",
                     "packing fraction in the bulk columns at y = at"));
  out.push_back(pick(set, "profiles", "slice_velocity", 2 * ic + 1, "vy_centre", "<v_y> in the centre cell at y = at"));
  out.push_back(pick(set, "profiles", "slice_velocity", 1, "vy_wall", "<v_y> in the wall cell (x = -W/2) at y = at"));
  out.push_back(pick(set, "profiles", "slice_temperature", ic, "temperature_centre",
                     "granular temperature in the centre cell at y = at"));
  out.push_back(
      pick(set, "stress", "slice_sigma", 3 * ic + 2, "sigma_yy_centre", "sigma_yy in the centre cell at y = at"));
  {
    Observable d;
    d.name = "dissipation_rate";
    d.unit = "energy/time";
    d.description = "energy dissipated per unit time, whole system (engine counters per window)";
    if (dissipation_per_window.size() >= 2) {
      const es::BlockingResult b = es::block_average(dissipation_per_window);
      d.value = b.mean / window;
      d.error = b.error / window;
      d.converged = b.converged && std::isfinite(d.error);
    }
    out.push_back(d);
  }
  if (const es::Estimator* ft = set.find("free-times")) {
    Observable a;
    a.name = "alpha";
    a.description = "free-time density exponent (ML fit, x_min by KS; error: half the bootstrap 90% interval / 1.645)";
    const std::vector<es::NamedArray> st = ft->state();
    const es::NamedArray* t = es::find_array_or_null(st, "raw_time");
    const es::NamedArray* c = es::find_array_or_null(st, "raw_censored");
    const es::NamedArray* g = es::find_array_or_null(st, "raw_grain");
    if (t != nullptr && c != nullptr && g != nullptr && t->size() > 100) {
      std::vector<double> values;
      std::vector<std::uint8_t> cens;
      std::vector<std::uint64_t> groups;
      for (std::size_t k = 0; k < t->size(); ++k) {
        if (!(t->f64[k] > 0.0)) continue;
        values.push_back(t->f64[k]);
        cens.push_back(c->i64[k] != 0 ? 1 : 0);
        groups.push_back(static_cast<std::uint64_t>(g->i64[k]));
      }
      fit::PowerLawOptions po;
      po.bootstrap.replicates = bootstrap;
      po.bootstrap.threads = 1;  // results do not depend on it; keep the timing single-threaded
      const fit::PowerLawFit f = fit::fit_power_law({values, cens, groups}, po);
      a.value = f.alpha_density.value;
      a.error = (f.alpha_density.high - f.alpha_density.low) / (2.0 * 1.6448536269514722);
      a.converged = f.converged && std::isfinite(a.error) && f.bootstrap_alpha.size() >= 20;
    }
    out.push_back(a);
  }
  return out;
}

// Runs `engine` for s.duration in windows of `window`, recording the
// dissipation of each window; returns the CPU seconds.
double run_windows(Engine& engine, const Setup& s, double window, std::vector<double>& dissipation) {
  const double cpu0 = cpu_seconds();
  const double t0 = engine.time();
  const auto nwin = static_cast<std::size_t>(std::llround(s.duration / window));
  for (std::size_t k = 1; k <= nwin; ++k) {
    const double e0 = engine.counters().energy_dissipated;
    const RunResult r = engine.run({.duration = t0 + double(k) * window - engine.time()});
    if (r.reason == StopReason::kCollapse) throw CollapseError(r.message);
    dissipation.push_back(engine.counters().energy_dissipated - e0);
  }
  return cpu_seconds() - cpu0;
}

Row run_value(const Setup& s, const Knob& k, std::size_t vi) {
  const std::string& v = k.values[vi];
  Row row;
  row.knob = k.name;
  row.value = v;
  row.reference = vi == k.reference;
  Scene scene = s.scene;
  std::string cells;
  double window = s.window;
  std::size_t bootstrap = 200;
  switch (k.kind) {
    case KnobKind::kScene:
      scene = set_scene_keys(s.scene, scene_assignments(k, v));
      break;
    case KnobKind::kEstimator:
      if (k.name == "cells") {
        cells = v;
        std::replace(cells.begin(), cells.end(), 'x', ',');
      } else {
        window = number(v, k.name);
      }
      break;
    case KnobKind::kStream:
      break;
    case KnobKind::kFit:
      bootstrap = static_cast<std::size_t>(number(v, k.name));
      break;
  }
  const bool free_times = s.free_times || k.kind == KnobKind::kFit;
  if (k.kind == KnobKind::kScene) {  // the engine alone: what the knob costs
    Engine bare(scene, s.grains);
    std::vector<double> ignored;
    const double cpu = run_windows(bare, s, window, ignored);
    row.engine_rate = ratio_or_nan(double(bare.counters().collisions), cpu);
    row.engine_time_rate = ratio_or_nan(bare.time(), cpu);
  }
  Engine engine(scene, s.grains);
  const Counters before = engine.counters();
  auto set = observers(s, scene, cells, window, free_times);
  std::vector<double> dissipation;
  if (k.kind == KnobKind::kStream) {
    const fs::path file = s.dir / ("stream-" + k.name + "-" + v + ".h5");
    RecorderOptions ro;
    ro.precision = k.name == "precision" && v == "float32" ? StreamPrecision::kFloat32 : StreamPrecision::kFloat64;
    ro.compression = k.name == "compression" ? static_cast<int>(number(v, k.name)) : 0;
    {
      Recorder recorder(file.string(), engine, ro);
      engine.attach(&recorder);
      row.cpu = run_windows(engine, s, window, dissipation);
      recorder.close();
      row.bytes_per_event = double(fs::file_size(file)) / double(std::max<std::uint64_t>(recorder.rows(), 1));
    }
    StreamReader reader(file.string());
    ReplayOptions rep;
    rep.mode = ReplayMode::kColumns;  // what precision changes: the values the estimators read
    if (!reader.info().columns_complete && ro.precision == StreamPrecision::kFloat64) rep.mode = ReplayMode::kAuto;
    const double cpu0 = cpu_seconds();
    reader.replay({set.get()}, rep);
    row.replay_cpu = cpu_seconds() - cpu0;
    fs::remove(file);
  } else {
    engine.attach(set.get());
    row.cpu = run_windows(engine, s, window, dissipation);
  }
  row.collisions = engine.counters().collisions - before.collisions;
  row.simulated = engine.time();
  row.guard = guard_stats(scene, before, engine.counters());
  const double fit0 = cpu_seconds();
  row.observables = measure(*set, dissipation, window, bootstrap);
  if (k.kind == KnobKind::kFit) row.fit_cpu = cpu_seconds() - fit0;
  return row;
}

nlohmann::json num(double x) { return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr); }

double deviation(const Observable& a, const Observable& ref) {
  const double e = std::hypot(a.error, ref.error);
  if (!std::isfinite(e) || !std::isfinite(a.value) || !std::isfinite(ref.value)) return kNaN;
  if (e == 0.0) return a.value == ref.value ? 0.0 : kNaN;
  return (a.value - ref.value) / e;
}

std::string cell(const Observable& o, double dev) {
  if (!std::isfinite(o.value)) return "–";
  std::string s = format("%.4g ± %.2g", o.value, o.error);
  if (!o.converged) s += " (nc)";
  if (std::isfinite(dev)) s += std::abs(dev) < 0.05 && dev != 0.0 ? format(" [%+.1eσ]", dev) : format(" [%+.1fσ]", dev);
  return s;
}

}  // namespace

CLI::App* add_tradeoff_command(CLI::App& app, std::shared_ptr<TradeoffOptions>& options) {
  options = std::make_shared<TradeoffOptions>();
  TradeoffOptions& o = *options;
  CLI::App* cmd = app.add_subcommand(
      "tradeoff",
      "Measure what each knob costs (collisions and simulated time per CPU second) and what it changes\n"
      "(observables with errors, deviation in sigma from the knob's most accurate value), all runs starting\n"
      "from one steady state. Writes DIR/tradeoff.json, DIR/tradeoff.md and DIR/tradeoff.png (docs/tradeoffs.md).");
  o.command = cmd;
  cmd->add_option("SCENE", o.scene, "Scene file (TOML)")->required();
  cmd->add_option("--knob", o.knobs,
                  "KEY=V1,V2,...: tc, v_threshold (0: no collapse model), collapse_model, sync_every, cells (NXxNY),\n"
                  "window, precision, compression, bootstrap, or any scene key TABLE.KEY (repeatable)")
      ->type_name("KEY=V,...")
      ->required()
      ->allow_extra_args(false)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  cmd->add_option("--time,-t", o.time, "Simulated time of every run (default 40; --quick 8)")
      ->type_name("T")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--transient", o.transient,
                  "Collisions run once to reach the steady state (default 2e7; --quick 7e6)")
      ->type_name("COUNT")
      ->check(count_validator());
  cmd->add_option("--window", o.window, "Estimator window (default: --time / 200)")
      ->type_name("DT")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--at", o.at, "Height of the profiles (default 100, the paper's)")->type_name("Y");
  cmd->add_flag("--quick", o.quick, "Short runs (a smoke test of the trade, not a measurement)");
  cmd->add_flag("--free-times", o.free_times,
                "Also measure alpha (the free-time exponent; a bootstrap knob implies it)");
  cmd->add_option("--out,-o", o.out, "Output directory (created)")->type_name("DIR")->required();
  cmd->add_option("--python", o.python, "Python with matplotlib for the figure (default /usr/bin/python3)")
      ->type_name("EXE");
  cmd->add_option("--scene-set", o.scene_set, "Scene key of the reference scene (repeatable; validated like the file)")
      ->type_name("TABLE.KEY=VALUE");
  return cmd;
}

int tradeoff_command(const TradeoffOptions& o) {
  std::vector<Knob> knobs;
  for (const std::string& text : o.knobs) knobs.push_back(parse_knob(text));
  Setup s;
  s.scene = set_scene_keys(load_scene(o.scene), o.scene_set);
  s.duration = o.time > 0 ? o.time : (o.quick ? 8.0 : 40.0);
  s.window = o.window > 0 ? o.window : s.duration / 200.0;
  s.at = o.at;
  s.free_times = o.free_times;
  // Refuse a bad value before any time is spent: scene values are validated
  // like the file, estimator values by building the estimators once.
  const auto check_window = [&](double w, const std::string& what) {
    if (!(w > 0) || s.duration / w < 2 || s.duration / w > 1e6) {
      throw UsageError(what + ": must leave between 2 and 1e6 windows in --time " +
                       estimators::format_number(s.duration));
    }
  };
  check_window(s.window, "--window " + estimators::format_number(s.window));
  for (const Knob& k : knobs) {
    for (const std::string& v : k.values) {
      if (k.kind == KnobKind::kScene) set_scene_keys(s.scene, scene_assignments(k, v));
      if (k.name == "window") check_window(number(v, k.name), "--knob window=" + v);
      if (k.name == "cells") {
        std::string cells = v;
        std::replace(cells.begin(), cells.end(), 'x', ',');
        try {
          observers(s, s.scene, cells, s.window, false);
        } catch (const UsageError& e) {
          throw UsageError("--knob cells=" + v + ": " + e.what());
        }
      }
    }
  }
  if (s.scene.domain == DomainKind::kChute && !(s.at > 0 && s.at < s.scene.height)) {
    throw UsageError(format("--at %g: must be inside the chute (0, %g)", s.at, s.scene.height));
  }
  s.dir = o.out;
  std::error_code ec;
  fs::create_directories(s.dir, ec);
  if (ec || !fs::is_directory(s.dir)) throw std::runtime_error("--out " + o.out + ": cannot create the directory");
  const std::uint64_t transient =
      o.transient.empty() ? (o.quick ? 7'000'000 : 20'000'000) : parse_count(o.transient, "--transient");

  std::fprintf(stderr, "granular tradeoff: transient of %llu collisions\n", static_cast<unsigned long long>(transient));
  const double cpu_transient0 = cpu_seconds();
  Progress progress("granular tradeoff", false);
  {
    Engine warm(s.scene);
    progress.start("transient", static_cast<double>(transient), "collisions");
    for (std::uint64_t done = 0; done < transient;) {
      const RunResult r = warm.run({.collisions = std::min<std::uint64_t>(transient - done, 1'000'000)});
      if (r.reason == StopReason::kCollapse) throw CollapseError("transient: " + r.message);
      done += r.collisions;
      progress.update(static_cast<double>(done));
    }
    progress.clear();
    granular::write_checkpoint(warm, (s.dir / "steady.h5").string());
    const Snapshot snap = warm.snapshot();
    for (std::size_t i = 0; i < snap.r.size(); ++i) s.grains.push_back({snap.r[i], snap.v[i], 2.0 * snap.radius[i]});
  }
  const double cpu_transient = cpu_seconds() - cpu_transient0;

  nlohmann::json j;
  j["scene"] = o.scene;
  j["grains"] = s.grains.size();
  j["transient_collisions"] = transient;
  j["transient_cpu_seconds"] = cpu_transient;
  j["time"] = s.duration;
  j["window"] = s.window;
  j["at"] = s.at;
  j["quick"] = o.quick;
  j["steady_state"] = (s.dir / "steady.h5").string();
  j["rows"] = nlohmann::json::array();
  std::string md = format(
      "# granular tradeoff: %s\n\n%zu grains; every run starts from one steady state (after %llu "
      "collisions) and runs %g time units; errors are block-averaged (windows of %g); "
      "[±Nσ] is the deviation from the knob's reference row (★); (nc): error not converged.%s\n",
      o.scene.c_str(), s.grains.size(), static_cast<unsigned long long>(transient), s.duration, s.window,
      o.quick ? " **Quick run: a smoke test, not a measurement.**" : "");
  std::size_t values_total = 0, values_done = 0;
  for (const Knob& k : knobs) values_total += k.values.size();
  progress.start("runs", static_cast<double>(values_total), "knob values");
  for (const Knob& k : knobs) {
    std::vector<Row> rows;
    for (std::size_t vi = 0; vi < k.values.size(); ++vi, progress.update(static_cast<double>(++values_done))) {
      std::fprintf(stderr, "granular tradeoff: %s = %s (%zu of %zu)\n", k.name.c_str(), k.values[vi].c_str(), vi + 1,
                   k.values.size());
      try {
        rows.push_back(run_value(s, k, vi));
      } catch (const UsageError&) {
        throw;
      } catch (const std::exception& e) {  // one value failing does not lose the others
        Row failed;
        failed.knob = k.name;
        failed.value = k.values[vi];
        failed.reference = vi == k.reference;
        failed.error = e.what();
        std::fprintf(stderr, "granular tradeoff: %s = %s failed: %s\n", k.name.c_str(), k.values[vi].c_str(), e.what());
        rows.push_back(failed);
      }
    }
    const Row& ref = rows[k.reference];
    const Row* shape = &ref;  // a row that has observables (for the table's columns)
    for (const Row& r : rows) {
      if (shape->observables.empty() && !r.observables.empty()) shape = &r;
    }
    md += "\n## " + k.name + " (reference ★: " + k.rule + ")\n\n";
    md += "| value | coll/cpu-s | time/cpu-s |";
    const bool scene_knob = k.kind == KnobKind::kScene;
    if (scene_knob) md += " engine time/cpu-s | elastic by model | effective mu |";
    if (k.kind == KnobKind::kStream) md += " bytes/event | replay cpu s |";
    if (k.kind == KnobKind::kFit) md += " fit cpu s |";
    for (const Observable& ob : shape->observables) md += " " + ob.name + " |";
    md += "\n|";
    const std::size_t columns = 3 + (scene_knob ? 3 : 0) + (k.kind == KnobKind::kStream ? 2 : 0) +
                                (k.kind == KnobKind::kFit ? 1 : 0) + shape->observables.size();
    for (std::size_t c = 0; c < columns; ++c) md += "---|";
    md += "\n";
    for (const Row& r : rows) {
      nlohmann::json row;
      row["knob"] = r.knob;
      row["value"] = r.value;
      row["reference"] = r.reference;
      if (!r.error.empty()) {
        row["error"] = r.error;
        j["rows"].push_back(row);
        md += "| " + r.value + (r.reference ? " ★" : "") + " | failed: " + r.error + " |\n";
        continue;
      }
      row["collisions"] = r.collisions;
      row["simulated_time"] = r.simulated;
      row["cpu_seconds"] = r.cpu;
      row["collisions_per_cpu_second"] = num(ratio_or_nan(double(r.collisions), r.cpu));
      row["simulated_time_per_cpu_second"] = num(ratio_or_nan(r.simulated, r.cpu));
      row["engine_collisions_per_cpu_second"] = num(r.engine_rate);
      row["engine_simulated_time_per_cpu_second"] = num(r.engine_time_rate);
      row["elastic_by_model_fraction"] = r.guard.elastic_fraction;
      row["effective_mu"] = r.guard.effective_mu;
      row["energy_kept_by_model_fraction"] = r.guard.energy_kept_fraction;
      if (k.kind == KnobKind::kStream) {
        row["bytes_per_event"] = num(r.bytes_per_event);
        row["replay_cpu_seconds"] = num(r.replay_cpu);
      }
      if (k.kind == KnobKind::kFit) row["fit_cpu_seconds"] = num(r.fit_cpu);
      md += "| " + r.value + (r.reference ? " ★" : "") + " | " +
            format("%.3g", ratio_or_nan(double(r.collisions), r.cpu)) + " | " +
            format("%.3g", ratio_or_nan(r.simulated, r.cpu)) + " |";
      if (scene_knob) {
        md += format(" %.3g | %.2f%% | %.4f |", r.engine_time_rate, 100.0 * r.guard.elastic_fraction,
                     r.guard.effective_mu);
      }
      if (k.kind == KnobKind::kStream) md += format(" %.2f | %.2f |", r.bytes_per_event, r.replay_cpu);
      if (k.kind == KnobKind::kFit) md += format(" %.2f |", r.fit_cpu);
      nlohmann::json obs = nlohmann::json::object();
      for (std::size_t q = 0; q < r.observables.size(); ++q) {
        const Observable& ob = r.observables[q];
        const double dev = r.reference ? 0.0 : q < ref.observables.size() ? deviation(ob, ref.observables[q]) : kNaN;
        obs[ob.name] = {{"value", num(ob.value)},      {"error", num(ob.error)}, {"converged", ob.converged},
                        {"deviation_sigma", num(dev)}, {"unit", ob.unit},        {"description", ob.description}};
        md += ' ';
        md += cell(ob, r.reference ? kNaN : dev);
        md += " |";
      }
      row["observables"] = obs;
      j["rows"].push_back(row);
      md += "\n";
    }
  }
  const fs::path json_path = s.dir / "tradeoff.json", md_path = s.dir / "tradeoff.md",
                 png_path = s.dir / "tradeoff.png";
  replace_file(json_path.string(), j.dump(2) + "\n");
  replace_file(md_path.string(), md);
  // The figure: deviation against speed, one panel per knob (plotting only).
  const std::string python = o.python.empty() ? "/usr/bin/python3" : o.python;
  const std::string script = find_installed_file("tradeoff.py", GRANULAR_SCRIPT_DIR);
  progress.clear();
  const int rc = spawn_process({python, script, json_path.string(), png_path.string()});
  if (rc != 0) {
    std::fprintf(stderr,
                 "granular tradeoff: the figure was not made (%s %s exited %d); the JSON and the table are written\n",
                 python.c_str(), script.c_str(), rc);
  }
  std::printf("%s", md.c_str());
  std::printf("\nwritten: %s, %s%s\n", json_path.c_str(), md_path.c_str(),
              rc == 0 ? (", " + png_path.string()).c_str() : "");
  bool failed = false;
  for (const auto& row : j["rows"]) failed = failed || row.contains("error");
  return rc == 0 && !failed ? kExitOk : kExitFailure;
}

}  // namespace granular::cli
