// granular — the engine's state as plain arrays: the one way into it from
// outside the engine (checkpoints, the event streams' initial state and
// keyframes). `Engine::capture_state` copies it out; `Engine::restore` builds
// an engine from it after checking it like a scene's initial state.
//
// The grain records and pending events are per-grain arrays (one value per
// grain, in engine order), and so is `cell_slot`, each grain's position in its
// cell's list: with `cell` it rebuilds the engine's cell lists in their order
// (a restored engine scans cells in the same order: bit-identical
// continuation) in memory ∝ N, whatever the grid's size. Every length comes
// from `state_sizes`, never from a file. A per-grain array added later is one
// more member, one more line in `visit_arrays`, and (if older states lack it)
// one more name in `optional_array`.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "granular/scene.hpp"

namespace granular {

struct EngineState {
  std::uint64_t grains = 0;
  double t_now = 0.0;
  double t_offset = 0.0;
  std::uint64_t next_sync = 0;
  double sample_interval = 0.0;
  double next_sample = 0.0;
  double energy_dissipated = 0.0;
  double energy_kept_by_model = 0.0;
  // Compensation terms of the two energy sums, Counters::injection_waits, the
  // stall window, and times_shifted = 1 when t_last and streak_start are on
  // the shifted clock (older states stored absolute times there; 0 also means
  // the stall window was not stored).
  double dissipated_comp = 0.0;
  double kept_comp = 0.0;
  std::uint64_t injection_waits = 0;
  std::uint64_t stall_c0 = 0;
  double stall_t0 = 0.0;
  double stall_ref = 0.0;
  std::uint64_t times_shifted = 0;
  // The stall window's start in velocity changes (pair collisions + wall and
  // floor hits, what the window counts). States written before the window
  // counted them lack it (kStallV0Absent): restored, the window then counts
  // its pair collisions since stall_c0 plus every velocity change since the
  // restore, and the trajectory continues bit for bit.
  static constexpr std::uint64_t kStallV0Absent = ~std::uint64_t{0};
  std::uint64_t stall_v0 = kStallV0Absent;
  // The arithmetic of the pair impulse: 0 (along the unit normal q: every
  // engine built from a scene, and states written before the choice, which
  // lack the value), 1 (along d: unbiased rounding, no linear energy drift;
  // set it here and Engine::restore to run with it). docs/physics.md.
  std::uint64_t impulse_rule = 0;
  std::vector<std::uint64_t> rng_state;  // 4 words
  std::vector<std::uint64_t> counters;   // 10 Counters fields, in declaration order
  // Per grain.
  std::vector<double> x, y, vx, vy, t, radius, t_pair, t_bound, t_last, streak_start;
  std::vector<std::uint32_t> cell, ncoll, partner, partner_ncoll, bound, id, streak;
  // Each grain's position in its cell's list (0 for a grain in no cell).
  std::vector<std::uint32_t> cell_slot;
  // Resting grains (Scene::rest only; empty otherwise, and then neither
  // written nor hashed, so a state without them is what it was before they
  // existed). rest_since: per grain, the time it fell asleep or the start of
  // its current run of calm events (+inf: none), on the shifted clock; which
  // grains rest is their `bound` (kAsleep). rest_counts: Counters'
  // rest_sleeps, rest_wakes, rest_bounces, rest_elastic, rest_kicks;
  // rest_energy: energy_removed_by_rest, energy_added_by_rest,
  // energy_kept_by_rest, rest_load_impulse. A state with rest on that lacks
  // them (written before resting grains existed) restores with every grain awake.
  std::vector<double> rest_since;
  std::vector<std::uint64_t> rest_counts;
  std::vector<double> rest_energy;
  // States written before cell_slot stored the engine's dense cell lists
  // instead (cell_n: nx * ny counts, cell_m: nx * ny * cap members). Read
  // only, when cell_slot is absent, and turned into cell_slot by
  // Engine::restore; never written, and not visited by `visit_arrays`.
  std::vector<std::uint32_t> legacy_cell_n, legacy_cell_m;
};

// A state in the layout written before cell_slot (the dense cell lists).
inline bool legacy_cells(const EngineState& s) {
  return s.cell_slot.empty() && (s.grains > 0 || !s.legacy_cell_n.empty() || !s.legacy_cell_m.empty());
}

// Scalars that states written by earlier versions lack; a reader that does
// not find one leaves it at its default (0): the counters are cumulative, so
// a continuation's own share of them is still exact.
inline bool optional_scalar(std::string_view name) {
  return name == "energy_kept_by_model" || name == "dissipated_comp" || name == "kept_comp" ||
         name == "injection_waits" || name == "stall_c0" || name == "stall_t0" || name == "stall_ref" ||
         name == "times_shifted" || name == "impulse_rule" || name == "stall_v0";
}

// Arrays that states written by earlier versions lack: a reader that does not
// find `cell_slot` reads the legacy `cell_n` and `cell_m` instead.
inline bool optional_array(std::string_view name) { return name == "cell_slot"; }

// Arrays a state holds only with resting grains (Scene::rest): empty
// otherwise, and then not written, not hashed, and not required by readers.
inline bool rest_array(std::string_view name) {
  return name == "rest_since" || name == "rest_counts" || name == "rest_energy";
}
inline constexpr std::size_t kRestCounts = 5, kRestEnergies = 4;

// Calls f(name, value&) for every scalar (double or std::uint64_t), in the
// stored order. The names are the attribute names of a checkpoint's /engine.
template <typename S, typename F>
void visit_scalars(S& s, F&& f) {
  f("grains", s.grains);
  f("t_now", s.t_now);
  f("t_offset", s.t_offset);
  f("next_sync", s.next_sync);
  f("sample_interval", s.sample_interval);
  f("next_sample", s.next_sample);
  f("energy_dissipated", s.energy_dissipated);
  f("energy_kept_by_model", s.energy_kept_by_model);
  f("dissipated_comp", s.dissipated_comp);
  f("kept_comp", s.kept_comp);
  f("injection_waits", s.injection_waits);
  f("stall_c0", s.stall_c0);
  f("stall_t0", s.stall_t0);
  f("stall_ref", s.stall_ref);
  f("times_shifted", s.times_shifted);
  f("impulse_rule", s.impulse_rule);
  f("stall_v0", s.stall_v0);
}

// Calls f(name, vector&) for every array, in the stored order (the dataset
// names of a checkpoint's /engine).
template <typename S, typename F>
void visit_arrays(S& s, F&& f) {
  f("rng_state", s.rng_state);
  f("counters", s.counters);
  f("x", s.x);
  f("y", s.y);
  f("vx", s.vx);
  f("vy", s.vy);
  f("t", s.t);
  f("radius", s.radius);
  f("cell", s.cell);
  f("ncoll", s.ncoll);
  f("t_pair", s.t_pair);
  f("t_bound", s.t_bound);
  f("partner", s.partner);
  f("partner_ncoll", s.partner_ncoll);
  f("bound", s.bound);
  f("id", s.id);
  f("t_last", s.t_last);
  f("streak_start", s.streak_start);
  f("streak", s.streak);
  f("cell_slot", s.cell_slot);
  f("rest_since", s.rest_since);
  f("rest_counts", s.rest_counts);
  f("rest_energy", s.rest_energy);
}

// The array lengths a scene implies for `grains` grains: per grain,
// rng_state, counters, and the legacy cell_n (cells) and cell_m (cell_slots),
// computed from the grid's shape without allocating it. Readers allocate only
// from these.
struct StateSizes {
  std::size_t grains = 0, cells = 0, cell_slots = 0;
  std::size_t of(std::string_view name) const;  // the expected length of array `name`
};
StateSizes state_sizes(const Scene& scene, std::size_t grains);

}  // namespace granular
