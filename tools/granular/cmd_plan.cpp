// granular plan — how long to run for a target error, from a results file's
// error bars and autocorrelation times (docs/cli.md; the formulas in
// docs/estimators.md, "Planning a run"; the library: planning.hpp).
//
//   granular plan results.h5 --target stress.slice_bulk_dy_sigma_yy=0.0005 --target profiles.slice_bulk_packing_fraction=1%
//   granular plan results.h5 --all --target 5%
//   granular plan results.h5 --target alpha=0.02 --fit fit.json
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "granular/io/results.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/estimators/planning.hpp"

namespace granular::cli {

struct PlanOptions {
  std::string file;                  // RESULTS.h5
  std::vector<std::string> targets;  // --target NAME=ERROR, or ERROR (the default for --all)
  bool all = false;                  // --all: every statistical result
  std::string fit;                   // --fit FIT.json (granular fit --json): alpha, path_alpha
  std::string json;                  // --json FILE
  bool list = false;                 // --list: name every result and exit
};

namespace {

namespace est = granular::estimators;
using nlohmann::json;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// One estimator's stored results, by the estimator's name.
struct Source {
  std::string name;
  std::vector<est::NamedArray> results;
  est::Options options;
};

std::string g3(double v) { return std::isfinite(v) ? format("%.3g", v) : std::string("unknown"); }

std::string shape_text(const std::vector<std::size_t>& shape) {
  if (shape.empty()) return "scalar";
  std::string s;
  for (std::size_t d : shape) {
    if (!s.empty()) s += 'x';
    s += std::to_string(d);
  }
  return s;
}

// Row-major flat index -> "[i,j,k]".
std::vector<std::size_t> unflatten(std::size_t flat, const std::vector<std::size_t>& shape) {
  std::vector<std::size_t> idx(shape.size());
  for (std::size_t d = shape.size(); d-- > 0;) {
    const std::size_t n = std::max<std::size_t>(shape[d], 1);
    idx[d] = flat % n;
    flat /= n;
  }
  return idx;
}

std::string index_text(const est::ResultPlan& p) {
  if (p.shape.empty() || p.elements == 0) return "";
  std::string s;
  for (std::size_t i : unflatten(p.worst, p.shape)) {
    if (!s.empty()) s += ',';
    s += std::to_string(i);
  }
  return "[" + s + "]";
}

double number_or_nan(const json& j, const std::string& key) {
  auto it = j.find(key);
  return it != j.end() && it->is_number() ? it->get<double>() : kNaN;
}

// alpha or path_alpha from `granular fit --json`: the bootstrap error (half
// the interval over the normal quantile of its level), the flights fitted and
// those completed.
est::AlphaFit read_alpha(const json& fit, const std::string& path, const std::string& name, const Source* free_times) {
  est::AlphaFit a;
  const std::string fit_key = name == "alpha" ? "free_time" : "free_path";
  if (!fit.contains(name) || !fit.contains("fits") || !fit["fits"].contains(fit_key)) {
    throw UsageError(path + ": no " + name + " (not a granular fit --json file?)");
  }
  const json& f = fit["fits"][fit_key];
  a.value = number_or_nan(fit, name);
  a.converged = fit.value(name + "_converged", false);
  const double lo = number_or_nan(fit, name + "_low"), hi = number_or_nan(fit, name + "_high");
  const double level = number_or_nan(fit, "level");
  const double replicates = number_or_nan(f, "bootstrap_replicates");
  a.error = replicates > 0 ? est::interval_error(lo, hi, level) : kNaN;
  if (!std::isfinite(a.error)) {
    a.error = number_or_nan(fit, name + "_sigma");
  }
  a.flights = number_or_nan(f, "n");
  const double dropped = number_or_nan(fit["fits"]["free_time"], "flights_not_recorded");
  a.flights_total = a.flights + (std::isfinite(dropped) ? dropped : 0.0);
  if (free_times != nullptr) {
    if (const est::NamedArray* obs = est::find_array_or_null(free_times->results, "observed"))
      a.observed_time = obs->f64.at(0);
    auto it = free_times->options.find("raw_cap");
    if (it != free_times->options.end()) {
      try {
        a.raw_cap = std::stod(it->second);
      } catch (const std::exception&) {
        a.raw_cap = 0;
      }
    }
  }
  return a;
}

json num(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

json plan_json(const est::ResultPlan& p) {
  json j;
  j["name"] = p.name;
  j["unit"] = p.unit;
  j["shape"] = p.shape;
  j["target"] = p.target.text;
  j["target_relative"] = p.target.relative;
  j["elements"] = p.elements;
  j["undefined"] = p.undefined;
  j["near_zero"] = p.near_zero;
  j["unconverged"] = p.unconverged;
  j["missing"] = p.missing;
  j["worst_index"] = p.elements > 0 ? json(unflatten(p.worst, p.shape)) : json(nullptr);
  j["value"] = num(p.value);
  j["error"] = num(p.error);
  j["tau"] = num(p.tau);
  j["converged"] = p.converged;
  j["target_error"] = num(p.target_error);
  j["factor"] = num(p.factor);
  j["converge_factor"] = num(p.converge_factor);
  j["observed_time"] = num(p.observed_time);
  j["time_needed"] = num(p.time_needed);
  j["collisions_needed"] = num(p.collisions_needed);
  j["cpu_seconds_needed"] = num(p.cpu_seconds_needed);
  j["reliable"] = p.reliable;
  j["note"] = p.note;
  return j;
}

}  // namespace

CLI::App* add_plan_command(CLI::App& app, std::shared_ptr<PlanOptions>& options) {
  options = std::make_shared<PlanOptions>();
  PlanOptions& o = *options;
  CLI::App* cmd =
      app.add_subcommand("plan",
                         "How long to run for a target error: from each result's error and autocorrelation time,\n"
                         "the simulated time, collisions and CPU time needed (T_needed = T (err / target)^2).\n"
                         "NAME is ESTIMATOR.ARRAY (e.g. stress.slice_bulk_dy_sigma_yy; --list names them), or alpha /\n"
                         "path_alpha with --fit. ERROR is absolute (in the result's unit) or relative (5%).");
  cmd->add_option("FILE", o.file, "Results file (granular run --out, granular estimate, granular merge)")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--target", o.targets, "NAME=ERROR (repeatable); a bare ERROR is the target of --all (default 5%)")
      ->type_name("NAME=ERROR")
      ->allow_extra_args(false)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  cmd->add_flag("--all", o.all, "Plan every statistical result of the file (and alpha, path_alpha with --fit)");
  cmd->add_option("--fit", o.fit, "granular fit --json output for this file: plans alpha and path_alpha")
      ->type_name("FILE")
      ->check(CLI::ExistingFile);
  cmd->add_option("--json", o.json, "Also write the plans as JSON to FILE")->type_name("FILE");
  cmd->add_flag("--list", o.list, "Name every result that can be planned, with its shape, and exit");
  return cmd;
}

int plan_command(const PlanOptions& o) {
  const io::ResultsFile file = io::read_results(o.file);
  const est::RunCost cost = est::run_cost(file.run);
  std::vector<Source> sources;
  for (const auto& e : file.estimators) {
    // The stored results (equal to the recomputed ones; reading them is cheaper).
    sources.push_back({e->name(), io::read_arrays(o.file, "/estimators/" + e->name() + "/results"), e->options()});
  }
  const auto find_source = [&](const std::string& name) -> const Source* {
    for (const Source& s : sources) {
      if (s.name == name) return &s;
    }
    return nullptr;
  };
  json fit;
  if (!o.fit.empty()) {
    std::ifstream in(o.fit);
    try {
      fit = json::parse(in);
    } catch (const json::exception& e) {
      throw UsageError("--fit " + o.fit + ": not JSON (" + e.what() + ")");
    }
  }

  if (o.list) {
    for (const Source& s : sources) {
      for (const std::string& a : est::statistical_results(s.results)) {
        const est::NamedArray& x = est::find_array(s.results, a);
        std::printf("%-45s %-10s %s\n", (s.name + "." + a).c_str(), shape_text(x.shape).c_str(),
                    x.unit.empty() ? "-" : x.unit.c_str());
      }
    }
    if (!o.fit.empty()) {
      std::printf("%-45s %-10s %s\n", "alpha", "scalar", "-");
      std::printf("%-45s %-10s %s\n", "path_alpha", "scalar", "-");
    }
    return kExitOk;
  }

  // The requests: NAME=ERROR, and the default target of --all.
  est::ErrorTarget all_target = est::parse_error_target("5%");
  std::vector<std::pair<std::string, est::ErrorTarget>> requests;
  for (const std::string& t : o.targets) {
    const auto eq = t.find('=');
    try {
      if (eq == std::string::npos) {
        if (!o.all) throw UsageError("--target " + t + ": give NAME=ERROR (a bare ERROR is the target of --all)");
        all_target = est::parse_error_target(t);
      } else {
        requests.emplace_back(t.substr(0, eq), est::parse_error_target(t.substr(eq + 1)));
      }
    } catch (const std::invalid_argument& e) {
      throw UsageError("--target " + t + ": " + e.what());
    }
  }
  if (o.all) {
    for (const Source& s : sources) {
      for (const std::string& a : est::statistical_results(s.results))
        requests.emplace_back(s.name + "." + a, all_target);
    }
    if (!o.fit.empty()) {
      requests.emplace_back("alpha", all_target);
      requests.emplace_back("path_alpha", all_target);
    }
  }
  if (requests.empty())
    throw UsageError("nothing to plan: give --target NAME=ERROR or --all (--list names the results)");

  std::vector<est::ResultPlan> plans;
  for (const auto& [name, target] : requests) {
    if (name == "alpha" || name == "path_alpha") {
      if (o.fit.empty()) {
        throw UsageError(o.file + ": " + name + " comes from granular fit: give --fit FIT.json (granular fit " +
                         o.file + " --json FIT.json)");
      }
      const est::AlphaFit a = read_alpha(fit, o.fit, name, find_source("free-times"));
      plans.push_back(est::plan_alpha(name, a, cost, target));
      continue;
    }
    const auto dot = name.find('.');
    const Source* s = dot == std::string::npos ? nullptr : find_source(name.substr(0, dot));
    if (s == nullptr) {
      std::string have;
      for (const Source& x : sources) have += (have.empty() ? "" : ", ") + x.name;
      throw UsageError(o.file + ": no result " + name + " (NAME is ESTIMATOR.ARRAY; the file holds the estimators " +
                       have + "; granular plan " + o.file + " --list names every result)");
    }
    const std::string array = name.substr(dot + 1);
    const std::vector<std::string> stat = est::statistical_results(s->results);
    if (std::find(stat.begin(), stat.end(), array) == stat.end()) {
      std::string have;
      for (std::size_t i = 0; i < stat.size(); ++i) have += (i ? ", " : "") + stat[i];
      throw UsageError(o.file + ": " + s->name + " has no statistical result " + array + " (it has: " + have + ")");
    }
    plans.push_back(est::plan_result(name, s->results, array, cost, target));
  }

  // ---- the table ----
  std::printf("%s: observed %s time units, %s collisions, %s CPU s%s\n", o.file.c_str(),
              g3(cost.simulated_time).c_str(), g3(cost.collisions).c_str(), g3(cost.cpu_seconds).c_str(),
              std::isfinite(cost.cpu_seconds)
                  ? ""
                  : " (CPU time of the simulation not recorded: results from a stream or a merge)");
  std::printf("%-44s %-24s %-5s %-11s %-10s %-10s %-10s %s\n", "name [worst element]", "value +- error", "conv",
              "target", "time", "collisions", "CPU s", "factor");
  for (const est::ResultPlan& p : plans) {
    const std::string label = p.name + index_text(p);
    if (p.elements == 0) {
      std::printf("%-44s %s\n", label.c_str(), p.note.c_str());
      continue;
    }
    std::string factor = !std::isfinite(p.factor) ? "unknown"
                         : p.factor <= 1.0        ? format("met (%.2gx)", p.factor)
                                                  : format("%.3gx", p.factor);
    if (!p.reliable && std::isfinite(p.factor)) factor += " (at least)";
    const std::string target = p.target.relative ? p.target.text + " = " + g3(p.target_error) : p.target.text;
    std::printf("%-44s %-24s %-5s %-11s %-10s %-10s %-10s %s\n", label.c_str(),
                (format("%.4g", p.value) + " +- " + format("%.2g", p.error)).c_str(), p.converged ? "yes" : "no",
                target.c_str(), g3(p.time_needed).c_str(), g3(p.collisions_needed).c_str(),
                g3(p.cpu_seconds_needed).c_str(), factor.c_str());
    if (p.elements > 1) {
      std::printf("    %zu of %zu elements miss the target, %zu not converged\n", p.missing, p.elements, p.unconverged);
    }
    if (!p.note.empty()) std::printf("    %s\n", p.note.c_str());
  }
  std::printf("factor = time needed / time observed (the whole run); T_needed = T (err / target)^2 at fixed tau_int\n");

  if (!o.json.empty()) {
    json j;
    j["file"] = o.file;
    j["fit"] = o.fit.empty() ? json(nullptr) : json(o.fit);
    j["formula"] = "T_needed = T_obs (err / target)^2; not converged: at least T >= 32 tau_int";
    j["simulated_time"] = num(cost.simulated_time);
    j["collisions"] = num(cost.collisions);
    j["cpu_seconds"] = num(cost.cpu_seconds);
    json rows = json::array();
    for (const est::ResultPlan& p : plans) rows.push_back(plan_json(p));
    j["plans"] = rows;
    replace_file(o.json, j.dump(2) + "\n");
  }
  return kExitOk;
}

}  // namespace granular::cli
