// granular estimate — run estimators on a recorded event stream and write
// their results (docs/cli.md, docs/estimators.md); also the helpers that
// `granular run --estimators` shares (building the set, writing results).
//
//   granular estimate run.h5 --estimators profiles,stress,fabric,energy --out results.h5
//   granular estimate --list
#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "bounds.hpp"
#include "commands.hpp"
#include "granular/io/results.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/estimators/planning.hpp"
#include "granular/estimators/plugin.hpp"
#include "granular/stream.hpp"
#include "granular/version.hpp"

namespace granular::cli {

namespace {

std::string all_names() {
  std::string s;
  for (const estimators::RegistryEntry& e : estimators::registered_estimators()) {
    if (!s.empty()) s += ",";
    s += e.name;
  }
  return s;
}

// Counts the pair collisions replayed (recorded in /run for granular plan).
struct PairCounter : Observer {
  std::uint64_t count = 0;
  std::uint32_t wants() const override { return kPairEvents; }
  void on_pair(const PairCollision&) override { ++count; }
};

}  // namespace

std::unique_ptr<estimators::EstimatorSet> make_estimator_set(const Scene& scene, const std::string& list,
                                                             const std::vector<std::string>& pairs) {
  std::vector<std::string> names;
  try {
    names = estimators::parse_estimator_list(list);
  } catch (const estimators::ConfigError& e) {
    throw UsageError(std::string("--estimators ") + list + ": " + e.what());
  }
  estimators::Options options;
  for (const std::string& p : pairs) {
    const auto eq = p.find('=');
    if (eq == std::string::npos || eq == 0) throw UsageError("--set " + p + ": must be KEY=VALUE (e.g. cells=25,150)");
    const std::string key = p.substr(0, eq);
    const auto dot = key.find('.');
    if (dot != std::string::npos) {
      const std::string who = key.substr(0, dot);
      bool named = false;
      for (const std::string& n : names) named = named || n == who;
      if (!named) throw UsageError("--set " + p + ": " + who + " is not among --estimators " + list);
    }
    options[key] = p.substr(eq + 1);
  }
  auto set = std::make_unique<estimators::EstimatorSet>();
  for (const std::string& n : names) {
    try {
      set->add(estimators::make_estimator(n, scene, options));
    } catch (const estimators::ConfigError& e) {
      throw UsageError(std::string("--set: ") + e.what());
    }
  }
  return set;
}

void add_plugin_option(CLI::App* command, std::vector<std::string>& plugins) {
  command
      ->add_option("--plugin", plugins,
                   std::string("Shared library of estimators to load (repeatable; also every library on ") +
                       estimators::kPluginPathVariable + ", docs/estimators.md)")
      ->type_name("FILE.so")
      ->allow_extra_args(false)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
}

void load_estimator_plugins(const std::vector<std::string>& plugins) {
  try {
    estimators::load_plugins(plugins);
  } catch (const estimators::PluginError& e) {
    throw UsageError(e.what());
  }
}

void record_plugins(std::map<std::string, std::string>& run) {
  std::string plugins;
  for (const estimators::Plugin& p : estimators::loaded_plugins()) plugins += (plugins.empty() ? "" : ":") + p.path;
  if (!plugins.empty()) run["plugins"] = plugins;
}

void write_estimator_results(const std::string& out, const estimators::EstimatorSet& set,
                             const std::map<std::string, std::string>& run_in) {
  std::vector<const estimators::Estimator*> list;
  for (std::size_t i = 0; i < set.size(); ++i) list.push_back(&set[i]);
  std::map<std::string, std::string> run = run_in;
  record_plugins(run);
  io::write_results(out, list, run);
  // The closing line: which results did not converge and how much longer to
  // run (planning.hpp); silent when every error converged.
  const std::string line = estimators::convergence_line(list, estimators::run_cost(run), out);
  if (!line.empty()) {
    auto tool = run.find("tool");
    std::fprintf(stderr, "%s: %s\n", tool != run.end() ? tool->second.c_str() : "granular", line.c_str());
  }
}

CLI::App* add_estimate_command(CLI::App& app, EstimateOptions& o) {
  CLI::App* cmd = app.add_subcommand(
      "estimate",
      "Run estimators on a recorded event stream and write their results (HDF5).\n"
      "Estimators are named by --estimators (granular estimate --list shows them); their options\n"
      "(grid, windows, slices; docs/estimators.md) by --set KEY=VALUE, or --set NAME.KEY=VALUE for one.");
  add_replay_options(cmd, o.replay);
  if (CLI::Option* file = cmd->get_option("FILE")) file->required(false);  // not with --list
  cmd->add_option("--estimators,-e", o.estimators, "Comma-separated estimator names (default: every registered one)")
      ->type_name("NAME,...");
  cmd->add_option("--out,-o", o.out, "Results file to write (HDF5, docs/format.md)")->type_name("FILE");
  cmd->add_option("--set", o.set, "Estimator option KEY=VALUE, e.g. cells=25,150 window=5 slices=100 (repeatable)")
      ->type_name("KEY=VALUE")
      ->allow_extra_args(false)  // one KEY=VALUE per --set: a positional FILE after it stays a FILE
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  cmd->add_flag("--list", o.list, "Name every estimator with a one-line description and exit");
  return cmd;
}

int estimate_command(const EstimateOptions& o) {
  if (o.list) {
    for (const estimators::RegistryEntry& e : estimators::registered_estimators()) {
      std::printf("%-10s %s\n", e.name.c_str(), e.description.c_str());
    }
    return kExitOk;
  }
  if (o.replay.stream.empty()) throw UsageError("a stream FILE is required (or --list)");
  if (o.out.empty()) throw UsageError("--out FILE is required (where the results go)");
  const StreamInfo info = StreamReader(o.replay.stream).info();
  const Scene& scene = info.scene;
  const std::string names = o.estimators.empty() ? all_names() : o.estimators;
  std::unique_ptr<estimators::EstimatorSet> set = make_estimator_set(scene, names, o.set);
  // Windows bounded by the stream's time span (bounds.hpp).
  check_time_resolutions(scene, speed_scale(scene, std::sqrt(2.0 * scene.init_temperature)),
                         info.time_end - info.time_start, set.get(), 0.0, "");
  // Estimators that use samples say how often, unless --sample-interval is given.
  ReplayCliOptions replay = o.replay;
  if (replay.sample_interval <= 0.0) replay.sample_interval = set->sample_interval();
  const double cpu0 = cpu_seconds();
  PairCounter pairs;
  const ReplayResult r = replay_stream(replay, {set.get(), &pairs}, "granular estimate");
  const double cpu = cpu_seconds() - cpu0;
  std::map<std::string, std::string> run;
  run["tool"] = "granular estimate";
  run["stream"] = o.replay.stream;
  run["replay_mode"] = replay_mode_name(r.mode);
  run["first_event"] = std::to_string(r.first_event);
  run["end_event"] = std::to_string(r.end_event);
  run["time_start"] = estimators::format_number(r.time_start);
  run["time_end"] = estimators::format_number(r.time_end);
  // What `granular plan` scales by; the CPU time of the simulation is not
  // known from a stream (the replay's is not it), so cpu_seconds stays absent.
  run["simulated_time"] = estimators::format_number(r.time_end - r.time_start);
  run["collisions"] = std::to_string(pairs.count);
  run["estimators"] = names;
  write_estimator_results(o.out, *set, run);
  std::printf("%-27s %s\n", "stream:", o.replay.stream.c_str());
  std::printf("%-27s %llu (events %llu to %llu), t = %.6g to %.6g, %s\n",
              "events:", static_cast<unsigned long long>(r.events()), static_cast<unsigned long long>(r.first_event),
              static_cast<unsigned long long>(r.end_event), r.time_start, r.time_end, replay_mode_name(r.mode));
  for (std::size_t i = 0; i < set->size(); ++i) {
    const estimators::Estimator& e = (*set)[i];
    const auto& res = e.results();
    std::printf("%-27s %lld windows of %.6g, observed %.6g\n", (e.name() + ":").c_str(),
                static_cast<long long>(estimators::find_array(res, "windows").i64.at(0)), e.config().window,
                estimators::find_array(res, "observed").f64.at(0));
  }
  std::printf("%-27s %.3f\n", "cpu seconds:", cpu);
  std::printf("%-27s %s\n", "results:", o.out.c_str());
  if (r.stopped_early) std::fprintf(stderr, "granular estimate: %s\n", r.warning.c_str());
  return kExitOk;
}

}  // namespace granular::cli
