// granular ensemble / granular sweep — replicas of a scene, and grids of
// scenes, each replica its own `granular run`, merged exactly.
//
//   granular ensemble SCENE --replicas R --out DIR [run options]
//   granular sweep SWEEP.toml --out DIR
//   mpirun -n K granular ensemble|sweep ...     (a build with MPI)
//
// Every replica is a child process `granular run SCENE --seed S_r ...`
// writing DIR/.../replicas/rNNNN.h5 (+ .json summary, .log): a replica that
// fails loses nothing else, and a restarted ensemble or sweep skips every
// replica whose results exist. Tasks (replicas; for a sweep, point x replica)
// are handed out dynamically over the ranks of an MPI job and over --jobs
// local processes per rank (task_pool.hpp). Rank 0 merges each point's
// replicas in replica order (merging.hpp), so the merged results are bit for
// bit the same on 1 rank, on K ranks, or from separate runs and
// `granular merge` of the replica files in that order (docs/scaling.md).
// toml++ with its internal checks throwing (the one way this project parses
// TOML: no sweep file can reach an assertion or an assumption of the parser).
#include "toml_checked.hpp"

#include <algorithm>
#include <cinttypes>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "commands.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/io/file_kind.hpp"
#include "granular/estimators/plugin.hpp"
#include "granular/scene.hpp"
#include "interrupt.hpp"
#include "merging.hpp"
#include "task_pool.hpp"

namespace granular::cli {

namespace fs = std::filesystem;
namespace es = granular::estimators;

namespace {

// Options forwarded to every replica's `granular run`.
struct RunArgs {
  std::string collisions, time, transient, events, cpu_time, estimators, sample_interval;
  std::vector<std::string> set, scene_set;

  std::vector<std::string> args() const {
    std::vector<std::string> a;
    auto opt = [&](const char* flag, const std::string& v) {
      if (!v.empty()) {
        a.push_back(flag);
        a.push_back(v);
      }
    };
    opt("--collisions", collisions);
    opt("--time", time);
    opt("--transient", transient);
    opt("--events", events);
    opt("--cpu-time", cpu_time);
    opt("--estimators", estimators);
    opt("--sample-interval", sample_interval);
    for (const std::string& s : set) opt("--set", s);
    for (const std::string& s : scene_set) opt("--scene-set", s);
    return a;
  }
};

void add_run_args(CLI::App* cmd, RunArgs& r) {
  const char* g = "Options of every replica's granular run";
  cmd->add_option("--collisions", r.collisions, "Collisions measured per replica")->type_name("COUNT")->group(g);
  cmd->add_option("--time", r.time, "Simulated time measured per replica")->type_name("T")->group(g);
  cmd->add_option("--transient", r.transient, "Collisions of transient per replica (not measured)")
      ->type_name("COUNT")
      ->group(g);
  cmd->add_option("--events", r.events, "Event limit per replica")->type_name("COUNT")->group(g);
  cmd->add_option("--cpu-time", r.cpu_time, "CPU-time limit per replica [s]")->type_name("S")->group(g);
  cmd->add_option("--estimators", r.estimators, "Estimators of every replica (required: they are what is merged)")
      ->type_name("NAME,...")
      ->group(g);
  cmd->add_option("--set", r.set, "Estimator option (repeatable)")->type_name("KEY=VALUE")->group(g);
  cmd->add_option("--sample-interval", r.sample_interval, "Snapshot interval")->type_name("DT")->group(g);
  cmd->add_option("--scene-set", r.scene_set, "Scene key set for every replica (repeatable)")
      ->type_name("TABLE.KEY=VALUE")
      ->group(g);
}

// The seed of replica r: base + r * 2^32 (mod 2^64). Replica 0 is the plain
// run with the base seed; the seeds of one ensemble are distinct for
// r < 2^32, and two ensembles whose base seeds differ by less than 2^32 share
// no seed. (The engine hashes its seed with splitmix64 before use.)
std::uint64_t replica_seed(std::uint64_t base, std::uint64_t r) { return base + (r << 32); }

std::string numbered(const char* prefix, std::size_t k) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%s%04zu", prefix, k);
  return buf;
}

// One replica of one point.
struct Task {
  std::size_t point = 0, replica = 0;
  std::uint64_t seed = 0;
  fs::path result;                // DIR/.../replicas/rNNNN.h5 (exists once done)
  std::vector<std::string> argv;  // the child's command line (writes result + ".partial")
  std::string log;
};

struct Point {
  std::map<std::string, std::string> keys;  // swept scene keys (sweep only)
  std::vector<std::string> scene_set;       // every scene assignment of its replicas
  Scene scene;                              // with them applied (validated)
  fs::path dir;                             // where its replicas and merged results go
  std::vector<std::size_t> tasks;
};

std::vector<Task> make_tasks(std::vector<Point>& points, const std::string& scene_path, const RunArgs& run,
                             std::size_t replicas, std::uint64_t base_seed, const std::string& self) {
  std::vector<Task> tasks;
  for (std::size_t p = 0; p < points.size(); ++p) {
    Point& pt = points[p];
    fs::create_directories(pt.dir / "replicas");
    RunArgs r = run;
    r.scene_set = pt.scene_set;
    const std::vector<std::string> common = r.args();
    for (std::size_t k = 0; k < replicas; ++k) {
      Task t;
      t.point = p;
      t.replica = k;
      t.seed = replica_seed(base_seed, k);
      const fs::path stem = pt.dir / "replicas" / numbered("r", k);
      t.result = stem.string() + ".h5";
      t.log = stem.string() + ".log";
      t.argv = {self, "run", scene_path};
      t.argv.insert(t.argv.end(), common.begin(), common.end());
      t.argv.insert(t.argv.end(), {"--seed", std::to_string(t.seed), "--out", t.result.string() + ".partial",
                                   "--summary", stem.string() + ".json"});
      pt.tasks.push_back(tasks.size());
      tasks.push_back(std::move(t));
    }
  }
  return tasks;
}

struct Progress {
  std::size_t done = 0, skipped = 0, failed = 0;
  std::vector<std::string> produced;  // result files this rank wrote
  std::vector<std::string> failures;  // "rNNNN (exit C, see LOG)"
};

// Runs this rank's share of the tasks, at most `jobs` children at a time.
// A replica is done when its run exits 0: its results are then renamed from
// .partial to their name, so an interrupted or killed replica leaves no
// result and runs again on restart.
Progress run_tasks(TaskPool& pool, const std::vector<Task>& tasks, int jobs, bool quiet) {
  Progress pr;
  std::map<int, std::size_t> running;  // pid -> task
  bool exhausted = false;
  auto finish = [&](int pid, int code) {
    const Task& t = tasks.at(running.at(pid));
    running.erase(pid);
    const fs::path partial = t.result.string() + ".partial";
    std::error_code ec;
    if (code == 0 && fs::exists(partial, ec)) {
      fs::rename(partial, t.result, ec);
      if (ec) {
        pr.failures.push_back(t.result.string() + ": cannot rename the results (" + ec.message() + ")");
        ++pr.failed;
        return;
      }
      pr.produced.push_back(t.result.string());
      ++pr.done;
      if (!quiet) std::fprintf(stderr, "granular: replica done: %s\n", t.result.c_str());
    } else {
      fs::remove(partial, ec);
      pr.failures.push_back(t.result.filename().string() + " of " + t.result.parent_path().parent_path().string() +
                            " (exit " + std::to_string(code) + ", see " + t.log + ")");
      ++pr.failed;
    }
  };
  while (true) {
    while (!exhausted && static_cast<int>(running.size()) < std::max(1, jobs) && stop_signal() == 0) {
      const std::int64_t k = pool.next(static_cast<std::int64_t>(tasks.size()));
      if (k < 0) {
        exhausted = true;
        break;
      }
      const Task& t = tasks[static_cast<std::size_t>(k)];
      std::error_code ec;
      if (fs::exists(t.result, ec)) {
        ++pr.skipped;
        continue;
      }
      running[start_process(t.argv, t.log)] = static_cast<std::size_t>(k);
    }
    if (running.empty()) break;
    if (stop_signal() != 0) {
      // Pass the stop on: each run writes what it has and exits; their
      // .partial files are removed, so they run again on restart.
      for (const auto& [pid, k] : running) kill(pid, SIGTERM);
    }
    int code = 0;
    const int pid = wait_any_process(code);
    if (running.count(pid) != 0) finish(pid, code);
  }
  // A stopped rank still takes its part in the collective steps, handing
  // out nothing more.
  if (!exhausted) {
    while (pool.next(static_cast<std::int64_t>(tasks.size())) >= 0) {
    }
  }
  return pr;
}

nlohmann::json to_json(const std::map<std::string, std::string>& m) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& [k, v] : m) j[k] = v;
  return j;
}

// Merges one point's replicas (every one done) into DIR/merged.h5, with
// /ensemble holding the between-replica spread; returns its summary (JSON).
nlohmann::json merge_point(const Point& pt, const std::vector<Task>& tasks, std::uint64_t base_seed,
                           const std::string& tool, const fs::path& out) {
  std::vector<std::string> paths;
  for (std::size_t k : pt.tasks) paths.push_back(tasks[k].result.string());
  Merged merged = merge_results_files(paths, tool);
  std::vector<io::ResultsFile> replicas;
  for (const std::string& p : paths) replicas.push_back(io::read_results(p));
  const Spread spread = replica_spread(replicas, merged.base);
  merged.run["replicas"] = std::to_string(paths.size());
  merged.run["seed_rule"] = "seed_r = base + r * 2^32 (mod 2^64), r = 0 .. replicas - 1";
  merged.run["base_seed"] = std::to_string(base_seed);
  std::vector<io::ExtraGroup> extra;
  extra.push_back({"/ensemble",
                   {{"replicas", std::to_string(paths.size())},
                    {"base_seed", std::to_string(base_seed)},
                    {"description", "between-replica spread: X_replica_mean, X_replica_err = sd_r(X_r) / sqrt(R)"}},
                   {}});
  for (const auto& [name, arrays] : spread.arrays) extra.push_back({"/ensemble/" + name, {}, arrays});
  std::vector<const es::Estimator*> list;
  for (const auto& e : merged.base.estimators) list.push_back(e.get());
  io::write_results(out.string(), list, merged.run, extra);
  nlohmann::json j;
  j["results"] = out.string();
  j["replicas"] = paths.size();
  j["run"] = to_json(merged.run);
  nlohmann::json ratios = nlohmann::json::object();
  for (const auto& [key, r] : spread.median_ratio) {
    ratios[key] = {{"median_replica_over_block_error", r}, {"elements", spread.elements.at(key)}};
  }
  j["spread"] = ratios;
  return j;
}

// One line per estimator: the median over its results of the median ratio
// replica error / block error, and the results far from 1 (DIR/ensemble.json
// has every one).
void print_spread(const nlohmann::json& summary, std::size_t replicas) {
  std::map<std::string, std::vector<std::pair<double, std::string>>> by;
  for (const auto& [key, v] : summary["spread"].items()) {
    const std::size_t slash = key.find('/');
    by[key.substr(0, slash)].emplace_back(v["median_replica_over_block_error"].get<double>(), key.substr(slash + 1));
  }
  std::printf(
      "%-27s median over results of (replica error / block error); ~1 when both agree, each ratio\n"
      "%-27s uncertain by ~%.0f%% with %zu replicas (every result: ensemble.json)\n",
      "spread:", "", 100.0 / std::sqrt(2.0 * static_cast<double>(replicas - 1)), replicas);
  for (auto& [name, list] : by) {
    std::vector<double> r;
    for (const auto& [x, n] : list) r.push_back(x);
    std::nth_element(r.begin(), r.begin() + static_cast<std::ptrdiff_t>(r.size() / 2), r.end());
    std::string far;
    std::sort(list.begin(), list.end());
    std::size_t shown = 0;
    for (auto it = list.rbegin(); it != list.rend() && shown < 4; ++it) {
      if (it->first > 2.0) {
        char ratio[32];
        std::snprintf(ratio, sizeof ratio, " %.2f", it->first);
        far += (far.empty() ? "; above 2: " : ", ") + it->second + ratio;
        ++shown;
      }
    }
    std::printf("  %-25s %.2f over %zu results%s\n", name.c_str(), r[r.size() / 2], list.size(), far.c_str());
  }
}

// The replicas (child `granular run`s) load the plug-ins this process
// loaded, and only those: through the search path they inherit.
void export_plugins_to_replicas() {
  std::string path;
  for (const es::Plugin& p : es::loaded_plugins()) path += (path.empty() ? "" : ":") + p.path;
  if (path.empty()) {
    unsetenv("GRANULAR_PLUGIN_PATH");
  } else {
    setenv("GRANULAR_PLUGIN_PATH", path.c_str(), 1);
  }
}

std::string self_path() {
  std::error_code ec;
  const fs::path p = fs::read_symlink("/proc/self/exe", ec);
  if (ec) throw std::runtime_error("cannot find this command's own path (/proc/self/exe)");
  return p.string();
}

}  // namespace

// --- granular ensemble --------------------------------------------------------------

struct EnsembleOptions {
  std::string scene, out;
  std::size_t replicas = 0;
  int jobs = 1;
  std::uint64_t seed = 0;
  bool quiet = false;
  RunArgs run;
  CLI::App* command = nullptr;
};

CLI::App* add_ensemble_command(CLI::App& app, std::shared_ptr<EnsembleOptions>& o) {
  o = std::make_shared<EnsembleOptions>();
  CLI::App* cmd = app.add_subcommand(
      "ensemble",
      "Run R independent replicas of a scene (seed_r = seed + r * 2^32) and merge them exactly into\n"
      "DIR/ensemble.h5, with the between-replica spread of every result beside the block-averaging\n"
      "error. Under mpirun the replicas are spread over the ranks (docs/scaling.md; " +
          std::string(TaskPool::built_with_mpi() ? "this build has MPI" : "this build has no MPI") + ").");
  o->command = cmd;
  cmd->add_option("SCENE", o->scene, "Scene file (TOML)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--replicas,-R", o->replicas, "Number of replicas (>= 2)")->required()->check(CLI::Range(2, 100000));
  cmd->add_option("--out,-o", o->out, "Output directory (replicas/, ensemble.h5, ensemble.json)")
      ->type_name("DIR")
      ->required();
  cmd->add_option("--jobs,-j", o->jobs, "Replicas run at once per process (default 1)")->check(CLI::Range(1, 1024));
  cmd->add_option("--seed", o->seed, "Base seed (default: the scene's)");
  cmd->add_flag("--quiet", o->quiet, "No line per finished replica");
  add_run_args(cmd, o->run);
  return cmd;
}

int ensemble_command(const EnsembleOptions& o) {
  if (o.run.estimators.empty())
    throw UsageError("--estimators is required: the replicas' estimators are what is merged");
  io::require_kind(o.scene, io::FileKind::kScene);  // a stream, checkpoint or results file: say so
  const Scene scene = set_scene_keys(load_scene(o.scene), o.run.scene_set);  // refused here as granular run would
  const std::uint64_t base = o.command->count("--seed") > 0 ? o.seed : scene.seed;
  TaskPool pool;
  catch_stop_signals();
  std::vector<Point> points(1);
  points[0].scene_set = o.run.scene_set;
  points[0].scene = scene;
  points[0].dir = o.out;
  export_plugins_to_replicas();
  const std::vector<Task> tasks = make_tasks(points, o.scene, o.run, o.replicas, base, self_path());
  const Progress pr = run_tasks(pool, tasks, o.jobs, o.quiet);
  pool.gather_files(pr.produced);
  const bool failed = pool.any(pr.failed > 0 || stop_signal() != 0);
  if (pool.rank() != 0) return failed ? kExitFailure : kExitOk;
  std::size_t have = 0;
  for (const Task& t : tasks) have += fs::exists(t.result) ? 1 : 0;
  if (have < tasks.size()) {
    for (const std::string& f : pr.failures) std::fprintf(stderr, "granular ensemble: replica failed: %s\n", f.c_str());
    std::fprintf(stderr,
                 "granular ensemble: %zu of %zu replicas done (kept in %s/replicas); run the same command again to "
                 "run the rest\n",
                 have, tasks.size(), o.out.c_str());
    return stop_signal() != 0 ? exit_code_for_signal(stop_signal()) : kExitFailure;
  }
  const fs::path merged = fs::path(o.out) / "ensemble.h5";
  nlohmann::json summary = merge_point(points[0], tasks, base, "granular ensemble", merged);
  summary["ranks"] = pool.size();
  summary["skipped_done"] = pr.skipped;
  replace_file((fs::path(o.out) / "ensemble.json").string(), summary.dump(2) + "\n");
  std::printf("%-27s %zu (seeds %" PRIu64 " + r * 2^32), %d rank%s\n", "replicas:", o.replicas, base, pool.size(),
              pool.size() == 1 ? "" : "s");
  std::printf("%-27s %s\n", "results:", merged.c_str());
  print_spread(summary, o.replicas);
  return failed ? kExitFailure : kExitOk;
}

// --- granular sweep -----------------------------------------------------------------

struct SweepOptions {
  std::string file, out;
  int jobs = 1;
  bool quiet = false, no_plot = false;
};

CLI::App* add_sweep_command(CLI::App& app, std::shared_ptr<SweepOptions>& o) {
  o = std::make_shared<SweepOptions>();
  CLI::App* cmd = app.add_subcommand(
      "sweep",
      "Run a grid of scene keys, each point an ensemble of replicas, merged per point; writes\n"
      "DIR/index.json, DIR/table.{json,md} and DIR/sweep.png. Restartable: points and replicas\n"
      "already done are kept. Under mpirun the replicas are spread over the ranks (docs/scaling.md).");
  cmd->add_option("SWEEP", o->file, "Sweep file (TOML, docs/scaling.md)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--out,-o", o->out, "Output directory")->type_name("DIR")->required();
  cmd->add_option("--jobs,-j", o->jobs, "Replicas run at once per process (default 1)")->check(CLI::Range(1, 1024));
  cmd->add_flag("--quiet", o->quiet, "No line per finished replica");
  cmd->add_flag("--no-plot", o->no_plot, "Do not draw sweep.png");
  return cmd;
}

namespace {

[[noreturn]] void sweep_fail(const std::string& file, const std::string& key, const std::string& what) {
  throw UsageError(file + ": " + key + ": " + what);
}

std::string toml_value_text(const toml::node& n, const std::string& file, const std::string& key) {
  if (auto v = n.as_floating_point()) return es::format_number(v->get());
  if (auto v = n.as_integer()) return std::to_string(v->get());
  if (auto v = n.as_boolean()) return v->get() ? "true" : "false";
  if (auto v = n.as_string()) return "\"" + v->get() + "\"";
  if (auto a = n.as_array()) {
    std::string s = "[";
    for (std::size_t k = 0; k < a->size(); ++k) s += (k ? ", " : "") + toml_value_text(*a->get(k), file, key);
    return s + "]";
  }
  sweep_fail(file, key, "a value must be a number, a boolean, a string or an array of them");
}

std::string toml_string(const toml::table& t, const std::string& key, const std::string& file, bool required) {
  const toml::node* n = t.get(key);
  if (n == nullptr) {
    if (required) sweep_fail(file, key, "missing");
    return "";
  }
  if (auto s = n->as_string()) return s->get();
  if (auto v = n->as_floating_point()) return es::format_number(v->get());
  if (auto v = n->as_integer()) return std::to_string(v->get());
  sweep_fail(file, key, "must be a string or a number");
}

// An observable "ESTIMATOR/ARRAY[INDEX]" (INDEX into the flattened array,
// default 0) of a merged results file.
struct ObservableRef {
  std::string text, estimator, array;
  std::size_t index = 0;
};

ObservableRef parse_observable(const std::string& text, const std::string& file) {
  ObservableRef o;
  o.text = text;
  const std::size_t slash = text.find('/');
  if (slash == std::string::npos || slash == 0) {
    sweep_fail(file, "table.observables", "\"" + text + "\": expected ESTIMATOR/RESULT[INDEX]");
  }
  o.estimator = text.substr(0, slash);
  std::string rest = text.substr(slash + 1);
  const std::size_t br = rest.find('[');
  if (br != std::string::npos) {
    if (rest.back() != ']') sweep_fail(file, "table.observables", "\"" + text + "\": expected RESULT[INDEX]");
    const std::string idx = rest.substr(br + 1, rest.size() - br - 2);
    char* end = nullptr;
    const unsigned long long k = std::strtoull(idx.c_str(), &end, 10);
    if (idx.empty() || *end != '\0') sweep_fail(file, "table.observables", "\"" + text + "\": bad index");
    o.index = static_cast<std::size_t>(k);
    rest = rest.substr(0, br);
  }
  o.array = rest;
  return o;
}

nlohmann::json observe(const io::ResultsFile& f, const std::map<std::string, std::vector<es::NamedArray>>& spread,
                       const ObservableRef& o) {
  nlohmann::json j;
  j["name"] = o.text;
  for (const auto& e : f.estimators) {
    if (e->name() != o.estimator) continue;
    const auto& res = e->results();
    const es::NamedArray* x = es::find_array_or_null(res, o.array);
    if (x == nullptr || x->integer || o.index >= x->size()) break;
    auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
    j["value"] = num(x->f64[o.index]);
    j["unit"] = x->unit;
    if (const es::NamedArray* err = es::find_array_or_null(res, o.array + "_err")) j["error"] = num(err->f64[o.index]);
    if (const es::NamedArray* c = es::find_array_or_null(res, o.array + "_converged")) {
      j["converged"] = c->i64.at(o.index) != 0;
    }
    const auto it = spread.find(o.estimator);
    if (it != spread.end()) {
      if (const es::NamedArray* r = es::find_array_or_null(it->second, o.array + "_replica_err")) {
        j["replica_error"] = num(r->f64[o.index]);
      }
    }
    return j;
  }
  j["value"] = nullptr;
  j["missing"] = true;
  return j;
}

}  // namespace

int sweep_command(const SweepOptions& o) {
  toml::table spec;
  try {
    spec = toml::parse_file(o.file);
  } catch (const toml::parse_error& e) {
    std::ostringstream where;
    where << e.source().begin;
    throw UsageError(o.file + ": " + std::string(e.description()) + " (" + where.str() + ")");
  } catch (const toml_checked::TomlCheckFailed& e) {
    throw UsageError(o.file + ": not valid TOML (" + std::string(e.what()) + ")");
  }
  const fs::path base_dir = fs::path(o.file).parent_path();
  std::string scene_path = toml_string(spec, "scene", o.file, true);
  if (fs::path(scene_path).is_relative()) scene_path = (base_dir / scene_path).lexically_normal().string();
  if (!fs::is_regular_file(scene_path)) sweep_fail(o.file, "scene", "no such file: " + scene_path);
  std::size_t replicas = 2;
  if (const toml::node* n = spec.get("replicas")) {
    const auto v = n->as_integer();
    if (v == nullptr || v->get() < 2 || v->get() > 100000)
      sweep_fail(o.file, "replicas", "must be an integer in [2, 100000]");
    replicas = static_cast<std::size_t>(v->get());
  }
  if (const std::string m = io::wrong_kind_message(scene_path, io::file_kind(scene_path), io::FileKind::kScene);
      !m.empty()) {
    sweep_fail(o.file, "scene", m);  // a stream, checkpoint or results file: say so
  }
  const Scene base_scene = load_scene(scene_path);
  std::uint64_t base_seed = base_scene.seed;
  if (const toml::node* n = spec.get("seed")) {
    const auto v = n->as_integer();
    if (v == nullptr || v->get() < 0) sweep_fail(o.file, "seed", "must be a non-negative integer");
    base_seed = static_cast<std::uint64_t>(v->get());
  }
  RunArgs run;
  if (const toml::node* n = spec.get("run")) {
    const toml::table* t = n->as_table();
    if (t == nullptr) sweep_fail(o.file, "run", "must be a table of granular run options");
    for (const auto& entry : *t) {
      // Not a structured binding: clang 14 cannot capture one in a lambda.
      const std::string key(entry.first.str());
      const toml::node& v = entry.second;
      auto strings = [&](std::vector<std::string>& out) {
        if (auto a = v.as_array()) {
          for (const auto& x : *a) {
            if (!x.is_string()) sweep_fail(o.file, "run." + key, "must be an array of strings");
            out.push_back(x.as_string()->get());
          }
        } else if (auto s = v.as_string()) {
          out.push_back(s->get());
        } else {
          sweep_fail(o.file, "run." + key, "must be a string or an array of strings");
        }
      };
      if (key == "set") {
        strings(run.set);
      } else if (key == "scene_set") {
        strings(run.scene_set);
      } else {
        static const std::map<std::string, std::string RunArgs::*> fields{
            {"collisions", &RunArgs::collisions},
            {"time", &RunArgs::time},
            {"transient", &RunArgs::transient},
            {"events", &RunArgs::events},
            {"cpu_time", &RunArgs::cpu_time},
            {"estimators", &RunArgs::estimators},
            {"sample_interval", &RunArgs::sample_interval}};
        const auto it = fields.find(key);
        if (it == fields.end()) {
          sweep_fail(o.file, "run." + key,
                     "unknown (known: collisions, time, transient, events, cpu_time, estimators, set, scene_set, "
                     "sample_interval)");
        }
        run.*(it->second) = toml_string(*t, key, o.file, true);
      }
    }
  }
  if (run.estimators.empty())
    sweep_fail(o.file, "run.estimators", "required: the replicas' estimators are what is merged");
  // The grid: every combination of the listed values, keys in sorted order,
  // the last key varying fastest.
  std::vector<std::pair<std::string, std::vector<std::string>>> axes;
  const toml::table* grid = spec.get("grid") != nullptr ? spec.get("grid")->as_table() : nullptr;
  if (grid == nullptr || grid->empty()) sweep_fail(o.file, "grid", "required: a table of scene keys and their values");
  for (const auto& [k, v] : *grid) {
    const std::string key(k.str());
    const toml::array* a = v.as_array();
    if (a == nullptr || a->empty()) sweep_fail(o.file, "grid." + key, "must be a non-empty array of values");
    std::vector<std::string> values;
    for (const auto& x : *a) values.push_back(toml_value_text(x, o.file, "grid." + key));
    axes.emplace_back(key, values);
  }
  std::sort(axes.begin(), axes.end());
  std::vector<ObservableRef> observables;
  bool fit = false;
  std::string plot_x, plot_y;
  if (const toml::node* n = spec.get("table")) {
    const toml::table* t = n->as_table();
    if (t == nullptr) sweep_fail(o.file, "table", "must be a table");
    if (const toml::node* obs = t->get("observables")) {
      const toml::array* a = obs->as_array();
      if (a == nullptr) sweep_fail(o.file, "table.observables", "must be an array of strings");
      for (const auto& x : *a) {
        if (!x.is_string()) sweep_fail(o.file, "table.observables", "must be an array of strings");
        observables.push_back(parse_observable(x.as_string()->get(), o.file));
      }
    }
    if (const toml::node* f = t->get("fit")) {
      if (!f->is_boolean()) sweep_fail(o.file, "table.fit", "must be true or false");
      fit = f->as_boolean()->get();
    }
    plot_x = toml_string(*t, "plot_x", o.file, false);
    plot_y = toml_string(*t, "plot_y", o.file, false);
  }
  for (const auto& [k, v] : spec) {
    static const std::set<std::string> known{"scene", "replicas", "seed", "run", "grid", "table"};
    if (known.count(std::string(k.str())) == 0) {
      sweep_fail(o.file, std::string(k.str()), "unknown key (known: scene, replicas, seed, run, grid, table)");
    }
  }
  if (plot_x.empty() && !axes.empty()) plot_x = axes.front().first;
  if (plot_y.empty() && !observables.empty()) plot_y = observables.front().text;

  std::vector<Point> points;
  std::size_t total = 1;
  for (const auto& ax : axes) total *= ax.second.size();
  if (total > 100000) sweep_fail(o.file, "grid", std::to_string(total) + " points: at most 100000");
  for (std::size_t n = 0; n < total; ++n) {
    Point p;
    p.scene_set = run.scene_set;
    std::size_t rest = n;  // mixed radix, the last key varying fastest
    std::vector<std::size_t> idx(axes.size());
    for (std::size_t a = axes.size(); a-- > 0;) {
      idx[a] = rest % axes[a].second.size();
      rest /= axes[a].second.size();
    }
    for (std::size_t a = 0; a < axes.size(); ++a) {
      p.keys[axes[a].first] = axes[a].second[idx[a]];
      p.scene_set.push_back(axes[a].first + "=" + axes[a].second[idx[a]]);
    }
    try {
      p.scene = set_scene_keys(base_scene, p.scene_set);
    } catch (const std::exception& e) {
      throw UsageError(o.file + ": grid point " + std::to_string(n) + ": " + e.what());
    }
    p.dir = fs::path(o.out) / "points" / numbered("p", n);
    points.push_back(std::move(p));
  }
  // A restart must run the same sweep: the spec is kept and compared.
  fs::create_directories(o.out);
  std::string spec_text;
  {
    std::ifstream in(o.file);
    std::stringstream ss;
    ss << in.rdbuf();
    spec_text = ss.str();
  }
  const fs::path kept = fs::path(o.out) / "sweep.toml";
  TaskPool pool;
  if (pool.rank() == 0) {
    if (fs::exists(kept)) {
      std::ifstream in(kept);
      std::stringstream ss;
      ss << in.rdbuf();
      if (ss.str() != spec_text) {
        throw UsageError(o.out + " holds another sweep (" + kept.string() + " differs from " + o.file +
                         "): use another --out, or the same sweep file to resume");
      }
    } else {
      replace_file(kept.string(), spec_text);
    }
  }
  pool.barrier();
  catch_stop_signals();
  export_plugins_to_replicas();
  const std::vector<Task> tasks = make_tasks(points, scene_path, run, replicas, base_seed, self_path());
  const Progress pr = run_tasks(pool, tasks, o.jobs, o.quiet);
  pool.gather_files(pr.produced);
  const bool failed = pool.any(pr.failed > 0 || stop_signal() != 0);
  if (pool.rank() != 0) return failed ? kExitFailure : kExitOk;

  nlohmann::json index, table = nlohmann::json::array();
  index["sweep"] = kept.string();
  index["scene"] = scene_path;
  index["replicas"] = replicas;
  index["base_seed"] = base_seed;
  index["ranks"] = pool.size();
  index["points"] = nlohmann::json::array();
  std::size_t complete = 0;
  for (std::size_t p = 0; p < points.size(); ++p) {
    const Point& pt = points[p];
    std::size_t have = 0;
    for (std::size_t k : pt.tasks) have += fs::exists(tasks[k].result) ? 1 : 0;
    nlohmann::json e;
    e["index"] = p;
    e["keys"] = to_json(pt.keys);
    e["dir"] = pt.dir.string();
    e["replicas_done"] = have;
    nlohmann::json row;
    row["point"] = p;
    row["keys"] = to_json(pt.keys);
    if (have == pt.tasks.size()) {
      const fs::path merged = pt.dir / "merged.h5";
      try {
        const nlohmann::json s = merge_point(pt, tasks, base_seed, "granular sweep", merged);
        e["results"] = merged.string();
        e["status"] = "done";
        e["spread"] = s["spread"];
        ++complete;
        const io::ResultsFile f = io::read_results(merged.string());
        std::map<std::string, std::vector<es::NamedArray>> spread;
        for (const auto& est : f.estimators)
          spread[est->name()] = io::read_arrays(merged.string(), "/ensemble/" + est->name());
        nlohmann::json obs = nlohmann::json::array();
        for (const ObservableRef& ob : observables) obs.push_back(observe(f, spread, ob));
        row["observables"] = obs;
        if (fit) {
          const fs::path fj = pt.dir / "fit.json";
          const int code = spawn_process({self_path(), "fit", merged.string(), "--quick", "--json", fj.string()},
                                         (pt.dir / "fit.log").string());
          if (code == 0) {
            std::ifstream in(fj);
            row["fit"] = nlohmann::json::parse(in, nullptr, false);
          } else {
            row["fit"] = {
                {"error", "granular fit exited " + std::to_string(code) + ", see " + (pt.dir / "fit.log").string()}};
          }
        }
      } catch (const std::exception& ex) {
        e["status"] = "failed";
        e["error"] = ex.what();
      }
    } else {
      e["status"] = have == 0 ? "pending" : "partial";
    }
    index["points"].push_back(e);
    table.push_back(row);
  }
  index["complete"] = complete;
  replace_file((fs::path(o.out) / "index.json").string(), index.dump(2) + "\n");
  replace_file((fs::path(o.out) / "table.json").string(), table.dump(2) + "\n");
  {
    std::string md = "| point |";
    for (const auto& [k, v] : axes) md += " " + k + " |";
    for (const ObservableRef& ob : observables) md += " " + ob.text + " | block err | replica err | converged |";
    md += "\n|---|";
    for (std::size_t a = 0; a < axes.size() + 4 * observables.size(); ++a) md += "---|";
    md += "\n";
    auto cell = [](const nlohmann::json& j, const char* key) {
      if (!j.contains(key) || j[key].is_null()) return std::string("—");
      if (j[key].is_boolean()) return std::string(j[key].get<bool>() ? "yes" : "no");
      return es::format_number(j[key].get<double>());
    };
    for (const nlohmann::json& row : table) {
      md += "| " + std::to_string(row["point"].get<std::size_t>()) + " |";
      for (const auto& [k, v] : axes) md += " " + row["keys"][k].get<std::string>() + " |";
      if (row.contains("observables")) {
        for (const nlohmann::json& ob : row["observables"]) {
          md += " " + cell(ob, "value") + " | " + cell(ob, "error") + " | " + cell(ob, "replica_error") + " | " +
                cell(ob, "converged") + " |";
        }
      } else {
        for (std::size_t q = 0; q < observables.size(); ++q) md += " (not done) | | | |";
      }
      md += "\n";
    }
    replace_file((fs::path(o.out) / "table.md").string(), md);
  }
  if (!o.no_plot && !plot_y.empty() && complete > 0) {
    const std::string script = find_installed_file("sweep.py", GRANULAR_SCRIPT_DIR);
    const int code = spawn_process({"/usr/bin/python3", script, (fs::path(o.out) / "table.json").string(), "--x",
                                    plot_x, "--y", plot_y, "--out", (fs::path(o.out) / "sweep.png").string()},
                                   (fs::path(o.out) / "sweep-plot.log").string());
    if (code != 0) {
      std::fprintf(stderr, "granular sweep: the figure failed (see %s)\n",
                   (fs::path(o.out) / "sweep-plot.log").c_str());
    }
  }
  std::printf("%-27s %zu of %zu complete (%zu replicas each), %d rank%s\n", "points:", complete, points.size(),
              replicas, pool.size(), pool.size() == 1 ? "" : "s");
  std::printf("%-27s %s\n", "index:", (fs::path(o.out) / "index.json").c_str());
  std::printf("%-27s %s\n", "table:", (fs::path(o.out) / "table.md").c_str());
  for (const std::string& f : pr.failures) std::fprintf(stderr, "granular sweep: replica failed: %s\n", f.c_str());
  if (complete < points.size()) {
    std::fprintf(stderr, "granular sweep: %zu points not complete; run the same command again to finish them\n",
                 points.size() - complete);
    return stop_signal() != 0 ? exit_code_for_signal(stop_signal()) : kExitFailure;
  }
  return failed ? kExitFailure : kExitOk;
}

}  // namespace granular::cli
