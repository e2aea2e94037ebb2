// granular run: a clean stop on SIGINT / SIGTERM (interrupt.hpp).
#include "interrupt.hpp"

#include <signal.h>

namespace granular::cli {
namespace {

volatile sig_atomic_t g_signal = 0;

void set_action(int signal, void (*handler)(int)) {
  struct sigaction sa {};
  sa.sa_handler = handler;
  // While the handler runs the other stop signal is held back, so one that
  // arrives at the same moment finds the default action and kills.
  sigemptyset(&sa.sa_mask);
  sigaddset(&sa.sa_mask, SIGINT);
  sigaddset(&sa.sa_mask, SIGTERM);
  sa.sa_flags = SA_RESTART;
  sigaction(signal, &sa, nullptr);
}

void on_stop_signal(int signal) {
  g_signal = signal;
  // One clean stop; any further signal takes its default action (sigaction is
  // async-signal-safe).
  set_action(SIGINT, SIG_DFL);
  set_action(SIGTERM, SIG_DFL);
}

}  // namespace

void catch_stop_signals() {
  g_signal = 0;
  set_action(SIGINT, on_stop_signal);
  set_action(SIGTERM, on_stop_signal);
}

int stop_signal() { return g_signal; }

}  // namespace granular::cli
