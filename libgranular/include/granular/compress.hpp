// granular — dense initial states by Lubachevsky–Stillinger growth
// (init.kind = "compress"; docs/physics.md "Dense initial states").
//
// The grains start dilute (random sequential addition at a low packing
// fraction, every diameter scaled by the same factor s0 < 1) and move as
// elastic hard disks whose diameters grow in proportion to their final ones,
// D_i(t) = s(t) D_i, until s = 1 (Lubachevsky & Stillinger, J. Stat. Phys. 60,
// 561 (1990); the event-driven algorithm of Skoge, Donev, Stillinger &
// Torquato, Phys. Rev. E 74, 041127 (2006)). No gravity acts during growth;
// in a chute the grains grow between the side walls, the floor and a lid at
// the fill height. After growth the velocities are redrawn at init.temperature
// (zero total momentum) and the state starts the run.
//
//   granular::CompressResult c = granular::compress_state(scene);
//   if (c.report.outcome == granular::CompressOutcome::kJammed) ... c.report.packing_fraction ...
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "granular/scene.hpp"

namespace granular {

enum class CompressOutcome {
  kReached,     // the grains reached their final diameters: packing_fraction == target_packing_fraction
  kJammed,      // below the target the reduced pressure passed kJamPressure: the packing jammed there
  kEventLimit,  // below the target, init.max_events events were spent
};

// The reduced pressure above which the growth counts the packing as jammed.
// Near jamming Z ~ 2 phi_J / (phi_J - phi) (free-volume theory in 2-D), so at
// Z = 1e6 the packing fraction is within ~2e-6 of the jamming density.
inline constexpr double kJamPressure = 1e6;

struct CompressReport {
  CompressOutcome outcome = CompressOutcome::kReached;
  double target_packing_fraction = 0.0;   // the final diameters' area / the growth region's area
  double packing_fraction = 0.0;          // reached (== target when kReached; the jamming density when kJammed)
  double initial_packing_fraction = 0.0;  // of the dilute random start
  // Z = P A / (N k T) from the collision virial over the last cycle of the
  // growth (1 for an ideal gas; it diverges at jamming; NaN when the growth
  // ended within N events, too few to measure it): 1 + sum(sigma_ij m
  // |u_n|) / (2 N e dt), e the mean kinetic energy per grain (= kT in 2-D),
  // u_n the normal approach speed, sigma_ij the contact distance.
  double reduced_pressure = 0.0;
  // Its statistical error, sqrt(sum (sigma_ij u_n)^2) / (2 N e dt): the
  // collisions taken as a compound Poisson process (correlated collisions
  // make it an underestimate). Z itself is measured during growth, out of
  // equilibrium: it depends on init.growth_rate.
  double reduced_pressure_err = 0.0;
  double region_height = 0.0;    // [length] y extent of the growth region (chute: the fill height h)
  double growth_rate = 0.0;      // init.growth_rate used
  std::uint64_t events = 0;      // events processed (collisions, wall hits, cell crossings, stale pops)
  std::uint64_t collisions = 0;  // pair collisions among them
  std::uint64_t cycles = 0;      // velocity rescalings (one every 10 N events)
  double cpu_seconds = 0.0;      // [s] processor time of the growth
  std::string message;           // kJammed / kEventLimit: one line naming the keys; empty when reached
};

struct CompressResult {
  CompressReport report;
  // Every grain at the end of the growth (ids = order): position, diameter
  // (the final one when reached; scaled by the reached s otherwise), and
  // velocity redrawn from init.temperature with zero mean.
  std::vector<GrainState> grains;
};

// The growth for the scene's init.packing_fraction, init.growth_rate and
// init.max_events, with diameters drawn by the scene's rule from scene.seed:
// exactly the state Engine(scene) starts from when init.kind = "compress"
// (which throws SceneError with report.message unless the target is reached).
// The scene must validate; its init.kind need not be "compress".
CompressResult compress_state(const Scene& scene);

// The same with the given final diameters (each in (0, d_max], one per
// grain; the scene must still validate, but grains.count is not used), for
// size distributions the diameter rule cannot draw (e.g. bidisperse).
// Throws SceneError for a bad diameter.
CompressResult compress_state(const Scene& scene, const std::vector<double>& diameters);

// "reached", "jammed", "event_limit".
const char* compress_outcome_name(CompressOutcome outcome);

}  // namespace granular
