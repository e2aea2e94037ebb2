// granular — the command-line front end: `granular <subcommand> ...`.
//
// This file only parses the command line and dispatches; each subcommand is in
// cmd_<name>.cpp (see commands.hpp). Exit codes are documented in docs/cli.md.
#include <hdf5.h>

#include <algorithm>
#include <cstdio>
#include <exception>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "commands.hpp"
#include "progress.hpp"
#include "granular/scene.hpp"
#include "granular/version.hpp"

namespace {

using granular::cli::CollapseError;
using granular::cli::UsageError;

// One line, whatever the message holds.
std::string one_line(std::string text) {
  for (char& c : text) {
    if (c == '\n' || c == '\r') c = ' ';
  }
  while (!text.empty() && text.back() == ' ') text.pop_back();
  return text;
}

void report(const std::string& who, const std::string& what) {
  std::fprintf(stderr, "%s: %s\n", who.c_str(), one_line(what).c_str());
}

// Runs a subcommand's body; every exception becomes one line on stderr and the
// exit code of its kind.
int guarded(const std::string& who, const std::function<int()>& body) {
  try {
    return body();
  } catch (const granular::SceneError& e) {
    report(who, e.what());
    return granular::cli::kExitBadInput;
  } catch (const UsageError& e) {
    report(who, e.what());
    return granular::cli::kExitBadInput;
  } catch (const CollapseError& e) {
    report(who, e.what());
    return granular::cli::kExitCollapse;
  } catch (const std::exception& e) {
    report(who, e.what());
    return granular::cli::kExitFailure;
  } catch (...) {
    report(who, "unknown error");
    return granular::cli::kExitFailure;
  }
}

}  // namespace

int main(int argc, char** argv) {
  // HDF5: no library shutdown at exit and no diagnostics on stderr. After a
  // failed H5Fclose (e.g. a stream on a full disk) HDF5 1.10 keeps the file's
  // identifier with a half-closed file behind it, and its atexit shutdown
  // (H5_term_library -> H5F__close_cb) then crashes with SIGSEGV after
  // printing hundreds of lines. Every file is closed by its owner before exit;
  // the messages are our own, one line each (docs/reliability.md).
  H5dont_atexit();
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  CLI::App app{
      "Event-driven simulation of inelastic hard disks (Denniston & Li 1999).\n"
      "Run `granular <command> --help` for the options of a command.",
      "granular"};
  app.set_version_flag("--version", std::string("granular ") + granular::kVersion, "Print the version and exit");
  app.require_subcommand(1);

  granular::cli::RunOptions run_options;
  granular::cli::BenchOptions bench_options;
  granular::cli::InfoOptions info_options;
  granular::cli::ReplayCommandOptions replay_options;
  granular::cli::EstimateOptions estimate_options;
  granular::cli::MergeOptions merge_options;
  std::shared_ptr<granular::cli::FitOptions> fit_options;            // defined in cmd_fit.cpp
  std::shared_ptr<granular::cli::ReportOptions> report_options;      // defined in cmd_report.cpp
  std::shared_ptr<granular::cli::TradeoffOptions> tradeoff_options;  // defined in cmd_tradeoff.cpp
  std::shared_ptr<granular::cli::PlanOptions> plan_options;          // defined in cmd_plan.cpp
  std::shared_ptr<granular::cli::EnsembleOptions> ensemble_options;  // defined in cmd_ensemble.cpp
  std::shared_ptr<granular::cli::SweepOptions> sweep_options;        // defined in cmd_ensemble.cpp
  // The subcommands, in the order of `granular --help`.
  const std::vector<std::pair<CLI::App*, std::function<int()>>> commands = {
      {granular::cli::add_run_command(app, run_options), [&] { return granular::cli::run_command(run_options); }},
      {granular::cli::add_bench_command(app, bench_options),
       [&] { return granular::cli::bench_command(bench_options); }},
      {granular::cli::add_info_command(app, info_options), [&] { return granular::cli::info_command(info_options); }},
      {granular::cli::add_replay_command(app, replay_options),
       [&] { return granular::cli::replay_command(replay_options); }},
      {granular::cli::add_estimate_command(app, estimate_options),
       [&] { return granular::cli::estimate_command(estimate_options); }},
      {granular::cli::add_merge_command(app, merge_options),
       [&] { return granular::cli::merge_command(merge_options); }},
      {granular::cli::add_fit_command(app, fit_options), [&] { return granular::cli::fit_command(*fit_options); }},
      {granular::cli::add_report_command(app, report_options),
       [&] { return granular::cli::report_command(*report_options); }},
      {granular::cli::add_tradeoff_command(app, tradeoff_options),
       [&] { return granular::cli::tradeoff_command(*tradeoff_options); }},
      {granular::cli::add_plan_command(app, plan_options), [&] { return granular::cli::plan_command(*plan_options); }},
      {granular::cli::add_ensemble_command(app, ensemble_options),
       [&] { return granular::cli::ensemble_command(*ensemble_options); }},
      {granular::cli::add_sweep_command(app, sweep_options),
       [&] { return granular::cli::sweep_command(*sweep_options); }},
  };
  // Every subcommand takes --progress-every (progress.hpp).
  for (const auto& entry : commands) granular::cli::add_progress_option(entry.first);

  // Plug-in estimators on every command that builds estimators by name.
  std::vector<std::string> plugins;
  const std::vector<std::string> plugin_commands = {"run", "estimate", "merge", "plan", "ensemble", "sweep"};
  for (const std::string& name : plugin_commands) granular::cli::add_plugin_option(app.get_subcommand(name), plugins);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help, --version
    std::string who = "granular";
    for (const auto& [command, body] : commands) {
      if (command->parsed()) who += " " + command->get_name();
    }
    report(who, std::string(e.what()) + " (see " + who + " --help)");
    return granular::cli::kExitBadInput;
  }

  for (const auto& entry : commands) {
    // Not a structured binding: clang 14 cannot capture one in a lambda.
    const auto& command = entry.first;
    const auto& body = entry.second;
    if (!command->parsed()) continue;
    const bool loads =
        std::find(plugin_commands.begin(), plugin_commands.end(), command->get_name()) != plugin_commands.end();
    return guarded("granular " + command->get_name(), [&] {
      if (loads) granular::cli::load_estimator_plugins(plugins);
      return body();
    });
  }
  return granular::cli::kExitBadInput;  // unreachable: require_subcommand(1)
}
