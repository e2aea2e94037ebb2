// granular_estimators_bench — the cost of each estimator per event on the
// paper's W = 50 chute (docs/performance.md, "Estimators").
//
// Every case restores the same warmed-up state (a checkpoint) and runs the
// same collisions: the engine alone (the baseline), each registered
// estimator attached on its own (with the engine's samples scheduled at the
// estimator's own sample_interval() when it uses samples), and all of them in
// one EstimatorSet (what `granular run --estimators` does).
// Options apply as on the command line: --set free-times.raw_cap=1000. Reported: collisions
// per CPU second, the ratio to the baseline, and the added CPU time per event
// and per collision.
//
// Each case is timed `--repeat` times (default 3), interleaved with the
// others, and its least CPU time is kept (the machine's other load only ever
// adds time).
//
// --cases a,b,... runs only those cases besides the engine alone (estimator
// names, or "all" for the set of every estimator). --warm N runs N collisions
// untimed after attaching (in every case, the engine alone too, so the same
// collisions are timed): the steady-state cost of a long run, where the
// estimators' one-off costs (the free-times raw sample filling up to
// raw_cap) are spent. --start FILE keeps the warmed-up chute in FILE (made
// once, restored by later runs).
//
//   granular_estimators_bench [--collisions N] [--repeat R] [--warm N] [--cases LIST] [--start FILE]
//                             [--json] [--set KEY=VALUE ...]
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "granular/checkpoint.hpp"
#include "granular/engine.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/scene.hpp"

namespace {

using namespace granular;
using namespace granular::estimators;

double cpu_now() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

struct Result {
  std::string name;
  double cpu = 0;
  std::uint64_t collisions = 0, events = 0;
};

}  // namespace

int main(int argc, char** argv) {
  std::uint64_t collisions = 3'000'000, warm = 0;
  int repeat = 3;
  std::vector<std::string> cases;  // empty: every case
  std::string start_file;
  bool json = false;
  Options options;
  for (int a = 1; a < argc; ++a) {
    const std::string arg = argv[a];
    if (arg == "--collisions" && a + 1 < argc) {
      collisions = static_cast<std::uint64_t>(std::stod(argv[++a]));
    } else if (arg == "--repeat" && a + 1 < argc) {
      repeat = std::max(1, std::atoi(argv[++a]));
    } else if (arg == "--warm" && a + 1 < argc) {
      warm = static_cast<std::uint64_t>(std::stod(argv[++a]));
    } else if (arg == "--start" && a + 1 < argc) {
      start_file = argv[++a];
    } else if (arg == "--cases" && a + 1 < argc) {
      const std::string list = argv[++a];
      for (std::size_t p = 0; p <= list.size();) {
        const std::size_t q = std::min(list.find(',', p), list.size());
        if (q > p) cases.push_back(list.substr(p, q - p));
        p = q + 1;
      }
    } else if (arg == "--json") {
      json = true;
    } else if (arg == "--set" && a + 1 < argc) {
      const std::string kv = argv[++a];
      const auto eq = kv.find('=');
      if (eq == std::string::npos) {
        std::fprintf(stderr, "granular_estimators_bench: --set %s: must be KEY=VALUE\n", kv.c_str());
        return 2;
      }
      options[kv.substr(0, eq)] = kv.substr(eq + 1);
    } else {
      std::fprintf(stderr,
                   "usage: granular_estimators_bench [--collisions N] [--repeat R] [--warm N] [--cases LIST] "
                   "[--start FILE] [--json] [--set KEY=VALUE ...]\n");
      return 2;
    }
  }
  try {
    const std::string scene_path = std::string(GRANULAR_DATA_DIR) + "/scenes/chute-w50-mu0.9-p0.5.toml";
    const Scene scene = load_scene(scene_path);
    const std::filesystem::path dir =
        std::filesystem::temp_directory_path() / ("granular-estimators-bench-" + std::to_string(getpid()));
    std::filesystem::create_directories(dir);
    const std::string start = start_file.empty() ? (dir / "start.h5").string() : start_file;
    if (start_file.empty() || !std::filesystem::exists(start)) {
      Engine e(scene);
      e.run({.collisions = 5'000'000});  // a flowing column
      granular::write_checkpoint(e, start);
    }
    const auto run_case = [&](const std::string& name, const std::function<void(Engine&)>& attach) {
      Engine e = granular::read_checkpoint(start);
      attach(e);
      for (std::uint64_t done = 0; done < warm; done += 200'000)
        e.run({.collisions = std::min<std::uint64_t>(200'000, warm - done)});
      const std::uint64_t e0 = e.counters().events;
      const double c0 = cpu_now();
      for (std::uint64_t done = 0; done < collisions; done += 200'000) e.run({.collisions = 200'000});
      Result r;
      r.name = name;
      r.cpu = cpu_now() - c0;
      r.collisions = collisions;
      r.events = e.counters().events - e0;
      return r;
    };
    std::vector<std::string> names;
    for (const RegistryEntry& r : registered_estimators()) names.push_back(r.name);
    const auto wanted = [&](const std::string& c) {
      return cases.empty() || std::find(cases.begin(), cases.end(), c) != cases.end();
    };
    for (const std::string& c : cases) {
      if (c != "all" && std::find(names.begin(), names.end(), c) == names.end()) {
        std::fprintf(stderr, "granular_estimators_bench: --cases: no estimator named %s\n", c.c_str());
        return 2;
      }
    }
    std::vector<Result> results;
    for (int rep = 0; rep < repeat; ++rep) {
      std::vector<Result> now;
      now.push_back(run_case("engine alone", [](Engine&) {}));
      for (const std::string& name : names) {
        if (!wanted(name)) continue;
        std::unique_ptr<Estimator> est = make_estimator(name, scene, options);
        now.push_back(run_case(name, [&](Engine& e) {
          e.attach(est.get());
          if (est->sample_interval() > 0.0) e.set_sample_interval(est->sample_interval());
        }));
      }
      if (wanted("all")) {
        EstimatorSet set;
        for (const std::string& name : names) set.add(make_estimator(name, scene, options));
        now.push_back(run_case("all (one EstimatorSet)", [&](Engine& e) {
          e.attach(&set);
          if (set.sample_interval() > 0.0) e.set_sample_interval(set.sample_interval());
        }));
      }
      if (rep == 0) results = now;
      for (std::size_t i = 0; i < now.size(); ++i) {
        if (now[i].cpu < results[i].cpu) results[i] = now[i];
      }
    }
    const double base = results.front().cpu;
    const double events = static_cast<double>(results.front().events);
    std::filesystem::remove_all(dir);
    if (!json) {
      std::printf("W = 50 chute, %llu collisions per case (%.0f events) after %llu untimed, grid %s, window %s\n",
                  static_cast<unsigned long long>(collisions), events, static_cast<unsigned long long>(warm),
                  to_options(make_estimator("stress", scene, options)->config()).at("cells").c_str(),
                  to_options(make_estimator("stress", scene, options)->config()).at("window").c_str());
      std::printf("%-30s %9s %14s %7s %12s %12s\n", "case", "cpu s", "coll/cpu-s", "ratio", "ns/event", "ns/collision");
    }
    for (const Result& r : results) {
      const double rate = static_cast<double>(r.collisions) / r.cpu;
      const double extra = r.cpu - base;
      if (json) {
        std::printf(
            "{\"case\": \"%s\", \"cpu_seconds\": %.4f, \"collisions\": %llu, \"events\": %llu, "
            "\"collisions_per_cpu_second\": %.6g, \"ratio\": %.4f, \"ns_per_event\": %.2f, "
            "\"ns_per_collision\": %.2f}\n",
            r.name.c_str(), r.cpu, static_cast<unsigned long long>(r.collisions),
            static_cast<unsigned long long>(r.events), rate, base / r.cpu, 1e9 * extra / events,
            1e9 * extra / static_cast<double>(r.collisions));
      } else {
        std::printf("%-30s %9.3f %14.4g %7.3f %12.1f %12.1f\n", r.name.c_str(), r.cpu, rate, base / r.cpu,
                    1e9 * extra / events, 1e9 * extra / static_cast<double>(r.collisions));
      }
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "granular_estimators_bench: %s\n", e.what());
    return 1;
  }
  return 0;
}
