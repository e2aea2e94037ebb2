// granular run: a clean stop on SIGINT / SIGTERM.
//
// catch_stop_signals() installs handlers that only record the signal; the run
// checks stop_signal() between chunks of events, stops, closes its stream and
// writes its results, checkpoint and summary (stop reason "interrupted"), and
// exits with 128 + the signal (130 for SIGINT, 143 for SIGTERM). The first
// signal puts both back to their default action, so a second one (of either
// kind) kills the process at once (docs/cli.md, docs/reliability.md).
#pragma once

namespace granular::cli {

void catch_stop_signals();
int stop_signal();  // the signal received since catch_stop_signals (0: none)
inline int exit_code_for_signal(int signal) { return 128 + signal; }

}  // namespace granular::cli
