// Load-time bounds on the time resolutions of a run (bounds.hpp).
#include "bounds.hpp"

#include <algorithm>
#include <cmath>

#include "commands.hpp"

namespace granular::cli {

double speed_scale(const Scene& scene, double rms_speed) {
  double v = std::isfinite(rms_speed) ? rms_speed : 0.0;
  const double g = std::hypot(scene.gravity.x, scene.gravity.y);
  v = std::max(v, std::sqrt(2.0 * g * scene.height));
  if (scene.has_injection()) v = std::max(v, std::hypot(scene.inject_velocity.x, scene.inject_velocity.y));
  return v;
}

namespace {

// The floor: kMinCrossingFraction * d_max / v (0 when nothing moves).
double resolution_floor(const Scene& scene, double speed) {
  return speed > 0.0 ? kMinCrossingFraction * scene.d_max() / speed : 0.0;
}

std::string floor_reason(const Scene& scene, double speed) {
  return format(
      "shorter than %g of the time a grain takes to cross its diameter (d_max / v = %.4g / %.4g = %.4g; "
      "v = max(rms speed, sqrt(2 |g| height), |injection.velocity|)): must be >= %.4g",
      kMinCrossingFraction, scene.d_max(), speed, scene.d_max() / speed, resolution_floor(scene, speed));
}

}  // namespace

void check_time_resolutions(const Scene& scene, double speed, double duration, const estimators::EstimatorSet* set,
                            double sample_interval, const std::string& sample_option) {
  const double floor = resolution_floor(scene, speed);
  if (sample_interval > 0.0) {
    const std::string what = sample_option + " " + format("%g", sample_interval);
    if (sample_interval < floor) throw UsageError(what + ": " + floor_reason(scene, speed));
    if (std::isfinite(duration) && duration / sample_interval > kMaxSamples) {
      throw UsageError(what + format(": a run of %.6g time units would take %.3g samples of every grain, at most %g "
                                     "(use a sample interval >= %.4g)",
                                     duration, duration / sample_interval, kMaxSamples, duration / kMaxSamples));
    }
  }
  if (set == nullptr) return;
  for (std::size_t i = 0; i < set->size(); ++i) {
    const estimators::Estimator& e = (*set)[i];
    const double w = e.config().window;
    const std::string what = "--set window=" + estimators::format_number(w) + " (" + e.name() + ")";
    const double budget = static_cast<double>(estimators::kWindowSumsBudget);
    if (static_cast<double>(e.window_bytes()) > budget / 2.0) {
      const estimators::Grid& g = e.grid();
      throw UsageError(format(
          "--set cells=%d,%d (%s): one window's sums take %.3g GiB, more than half the memory "
          "budget of %.0f GiB for all windows: use fewer cells",
          g.nx, g.ny, e.name().c_str(), static_cast<double>(e.window_bytes()) / 1073741824.0, budget / 1073741824.0));
    }
    if (w < floor) throw UsageError(what + ": " + floor_reason(scene, speed));
    if (!std::isfinite(duration)) continue;
    const double windows = std::ceil(duration / w) + 1.0;
    const double bytes = windows * static_cast<double>(e.window_bytes());
    if (bytes > budget) {
      const double w_min = duration / (budget / static_cast<double>(e.window_bytes()) - 1.0);
      throw UsageError(what + format(": a run of %.6g time units makes %.3g windows of %zu bytes of per-window sums "
                                     "(%.3g GiB), over the memory budget of %.0f GiB: use window >= %.4g",
                                     duration, windows, e.window_bytes(), bytes / 1073741824.0, budget / 1073741824.0,
                                     w_min));
    }
  }
}

}  // namespace granular::cli
