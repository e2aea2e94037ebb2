// Load-time bounds on the time resolutions of a run: the estimators' window
// and the sample interval (docs/reliability.md, "Bounds").
//
//   - A resolution shorter than kMinCrossingFraction of the time a grain takes
//     to cross its own diameter at the run's speed scale (d_max / v) is
//     refused whatever the run's length: it cannot resolve anything and its
//     count grows without bound (1e-300 hangs or exhausts memory).
//   - When the run's simulated length T is known (--time, or a stream's time
//     span), the windows must fit the memory budget (T / window windows of
//     each estimator's per-window sums <= kWindowSumsBudget) and the samples
//     must number at most kMaxSamples.
// A run whose length is not known in advance (--collisions) is also stopped by
// the sums themselves when its windows exceed the budget (sums.hpp).
#pragma once

#include <string>

#include "granular/estimators/estimator.hpp"
#include "granular/scene.hpp"

namespace granular::cli {

inline constexpr double kMinCrossingFraction = 1e-6;
inline constexpr double kMaxSamples = 1e8;

// [length/time] max(rms speed of the state, sqrt(2 |g| height), |injection.velocity|).
double speed_scale(const Scene& scene, double rms_speed);

// Throws UsageError naming the option and the limit. `duration` is the run's
// simulated length (infinity: not known); `sample_option` the option that set
// the sample interval (for the message).
void check_time_resolutions(const Scene& scene, double speed, double duration, const estimators::EstimatorSet* set,
                            double sample_interval, const std::string& sample_option);

}  // namespace granular::cli
