// granular estimators — the built-in estimators' typed configs and factories.
//
// Each built-in estimator is configured by a plain struct with the defaults
// of docs/estimators.md, derived from CommonConfig (grid, windows, slices),
// and built by make_<name>(scene, config). The text path
// (make_estimator(name, scene, {{"key", "value"}}), `--set`, a results file's
// options) parses the text into the same struct and calls the same
// constructor: one code path. Every key's rule is checked for a config built
// in code too (ConfigError "estimator: key = value: rule"). Left as they are,
// the grid's region and cells take the scene's defaults.
//
//   StressConfig c;
//   c.slices = {100.0};
//   c.window = 20.0;
//   std::unique_ptr<Estimator> e = make_stress(scene, c);
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "granular/estimators/estimator.hpp"
#include "granular/estimators/grid.hpp"
#include "granular/scene.hpp"

namespace granular::estimators {

// Only the common keys.
struct ProfilesConfig : CommonConfig {};
struct FabricConfig : CommonConfig {};
struct StressConfig : CommonConfig {};
struct EnergyConfig : CommonConfig {};

struct CorrelationConfig : CommonConfig {
  double x0 = 0.0, y0 = 133.0;   // [length] `origin`: the reference point (the paper: (0, 133))
  double strip = 4.0;            // [length] height of the strip centred on y0
  double bin_width = 2.0;        // [length] one mean diameter
  double sample_interval = 1.0;  // [time]
};

struct DiffusionConfig : CommonConfig {
  double x0 = 0.0, y0 = 180.0;   // [length] `origin`: the tagging point (the paper: (0, 180))
  double tag_width = 2.0;        // [length]
  double lag_max = 200.0;        // [time]
  double sample_interval = 0.5;  // [time]
  double pair_distance = 2.2;    // [length] (0: no pairs)
};

struct FreeTimesConfig : CommonConfig {
  FreeTimesConfig() { grid.nx = grid.ny = 1; }  // one cell unless `cells` is given
  int bins_per_decade = 20;
  double tau_lo = 1e-6, tau_hi = 1e3;    // [time] `tau_range`
  double path_lo = 1e-6, path_hi = 1e3;  // [length] `path_range`
  std::int64_t raw_cap = 1000000;        // raw values kept (0: none)
  bool attribute_end = false;            // `attribute`: "end" (true) or "start"
};

std::unique_ptr<Estimator> make_profiles(const Scene& scene, const ProfilesConfig& config = {});
std::unique_ptr<Estimator> make_fabric(const Scene& scene, const FabricConfig& config = {});
std::unique_ptr<Estimator> make_stress(const Scene& scene, const StressConfig& config = {});
std::unique_ptr<Estimator> make_energy(const Scene& scene, const EnergyConfig& config = {});
std::unique_ptr<Estimator> make_correlation(const Scene& scene, const CorrelationConfig& config = {});
std::unique_ptr<Estimator> make_diffusion(const Scene& scene, const DiffusionConfig& config = {});
std::unique_ptr<Estimator> make_free_times(const Scene& scene, const FreeTimesConfig& config = {});

// "" when the config is valid for the scene, else the one-line message
// "estimator: key = value: rule" that make_<name> would throw (ConfigError):
// every key's rule, checked without building the estimator (the shape of
// Ceres's Options::IsValid). make_<name> checks the same rules.
std::string validate(const Scene& scene, const ProfilesConfig& config);
std::string validate(const Scene& scene, const FabricConfig& config);
std::string validate(const Scene& scene, const StressConfig& config);
std::string validate(const Scene& scene, const EnergyConfig& config);
std::string validate(const Scene& scene, const CorrelationConfig& config);
std::string validate(const Scene& scene, const DiffusionConfig& config);
std::string validate(const Scene& scene, const FreeTimesConfig& config);

}  // namespace granular::estimators
