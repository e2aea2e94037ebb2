// The progress lines of every subcommand (progress.hpp, docs/cli.md).
#include "progress.hpp"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <optional>

#include "commands.hpp"

namespace granular::cli {
namespace {

constexpr double kDefaultEvery = 30.0;
constexpr double kTerminalEvery = 0.5;
constexpr double kInf = std::numeric_limits<double>::infinity();

std::optional<double> g_every;  // --progress-every, when given

double env_every() {
  const char* text = std::getenv("GRANULAR_PROGRESS_EVERY");
  if (text == nullptr || *text == '\0') return kDefaultEvery;
  char* end = nullptr;
  const double v = std::strtod(text, &end);
  if (end == text || *end != '\0' || !std::isfinite(v) || v < 0.0) {
    std::fprintf(stderr, "granular: warning: GRANULAR_PROGRESS_EVERY = %s: not a number of seconds >= 0; using %g\n",
                 text, kDefaultEvery);
    return kDefaultEvery;
  }
  return v;
}

}  // namespace

double progress_every() {
  if (!g_every) g_every = env_every();
  return *g_every;
}

void set_progress_every(double seconds) { g_every = seconds; }

void add_progress_option(CLI::App* command) {
  command
      ->add_option_function<double>(
          "--progress-every", [](double s) { set_progress_every(s); },
          "When stderr is not a terminal (a log, a batch job): one progress line every S seconds "
          "(default 30, or GRANULAR_PROGRESS_EVERY; 0: none)")
      ->type_name("S")
      ->check(finite_validator(true));
}

std::vector<std::string> progress_arguments() { return {"--progress-every", format("%.17g", progress_every())}; }

std::string short_count(double n) {
  if (n >= 1e9) return format("%.2fG", n / 1e9);
  if (n >= 1e6) return format("%.2fM", n / 1e6);
  if (n >= 1e3) return format("%.1fk", n / 1e3);
  return format("%.0f", n);
}

std::string clock_time(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "--:--";
  const long long s = std::llround(seconds);
  if (s >= 3600) return format("%lld:%02lld:%02lld", s / 3600, s / 60 % 60, s % 60);
  return format("%lld:%02lld", s / 60, s % 60);
}

Progress::Progress(std::string who, bool quiet) : who_(std::move(who)), wall0_(wall_seconds()) {
  terminal_ = isatty(STDERR_FILENO) != 0;
  interval_ = terminal_ ? kTerminalEvery : progress_every();
  enabled_ = !quiet && interval_ > 0.0;
  if (enabled_) thread_ = std::thread([this] { tick(); });
}

Progress::~Progress() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
  clear();
}

void Progress::start(std::string phase, double total, std::string unit) {
  std::lock_guard lock(mutex_);
  phase_ = std::move(phase);
  unit_ = std::move(unit);
  total_ = total;
  done_ = 0.0;
  t_ = std::numeric_limits<double>::quiet_NaN();
  t_total_ = kInf;
  phase0_ = wall_seconds();
  active_ = true;
}

void Progress::set_total(double total) {
  std::lock_guard lock(mutex_);
  total_ = total;
}

void Progress::update(double done, double t, double t_total) {
  std::lock_guard lock(mutex_);
  done_ = done;
  t_ = t;
  t_total_ = t_total;
}

void Progress::clear() {
  std::lock_guard lock(mutex_);
  active_ = false;
  if (terminal_ && shown_ > 0) {
    std::fprintf(stderr, "\r%s\r", std::string(shown_, ' ').c_str());
    std::fflush(stderr);
    shown_ = 0;
  }
}

std::string Progress::line() const {
  std::lock_guard lock(mutex_);
  return line_locked(wall_seconds());
}

std::string Progress::line_locked(double now) const {
  const double elapsed = now - phase0_;
  std::string s = who_ + ": " + phase_;
  if (unit_.empty()) {
    // A step without a count: how long it (and the command) has run.
    s += format(": elapsed %s (this step %s)", clock_time(now - wall0_).c_str(), clock_time(elapsed).c_str());
    return s;
  }
  const double rate = elapsed > 0 ? done_ / elapsed : 0.0;
  double eta = kInf;
  s += ": " + short_count(done_);
  if (total_ > 0) {
    s += " / " + short_count(total_) + " " + unit_ + format(" (%.1f%%)", 100.0 * done_ / total_);
    if (rate > 0) eta = (total_ - done_) / rate;
  } else {
    s += " " + unit_;
  }
  s += ", " + (rate >= 1000.0 ? short_count(rate) : format("%.3g", rate)) + "/s";
  if (std::isfinite(t_)) {
    s += format(", t = %.6g", t_);
    if (std::isfinite(t_total_)) {
      s += format(" / %.6g", t_total_);
      if (t_ > 0) eta = std::min(eta, (t_total_ - t_) * elapsed / t_);
    }
  }
  s += ", elapsed " + clock_time(now - wall0_) + ", ETA " + clock_time(eta);
  return s;
}

void Progress::tick() {
  std::unique_lock lock(mutex_);
  while (!stop_) {
    wake_.wait_for(lock, std::chrono::duration<double>(interval_), [this] { return stop_; });
    if (stop_ || !active_) continue;
    std::string s = line_locked(wall_seconds());
    if (terminal_) {
      const std::size_t width = s.size();
      if (s.size() < shown_) s.append(shown_ - s.size(), ' ');
      shown_ = width;
      std::fprintf(stderr, "\r%s", s.c_str());
    } else {
      std::fprintf(stderr, "%s\n", s.c_str());
    }
    std::fflush(stderr);
  }
}

}  // namespace granular::cli
